/* Direct volume rendering along one pixel's column of the perspective grid, one depth slab
 * at a time: colour, transmittance and depth so far come in from the previous slab
 * (prev_colour, prev_aux), slices [slice_begin, slice_end) are added, the sum goes out.
 * Front to back over the slices; each slice is the ray segment between its edges, sampled
 * at its centre plane (bilinear in x and y from texel fetches, exact at voxel centres),
 * mapped through the transfer function and composited with the opacity corrected for the
 * segment's length; the ray stops once the transmittance is below
 * TERMINATE_TRANSMITTANCE. Twin of sph_volume.reference.raycast_grid. */
vec4 lut_lookup(float t)
{
  float x = clamp(t, 0.0, 1.0) * float(LUT_SIZE - 1);
  int i0 = min(int(floor(x)), LUT_SIZE - 2);
  float f = x - float(i0);
  return mix(texelFetch(lut, i0, 0), texelFetch(lut, i0 + 1, 0), f);
}

float scale_value(float v)
{
#if LOG_SCALE
  return v > 0.0 ? log2(v) * value_scale + value_offset : 0.0;
#else
  return v * value_scale + value_offset;
#endif
}

float fetch_column(ivec2 i0, ivec2 i1, vec2 f, int slice)
{
  int k = slice - layer_base;
#if SAME_RES
  /* image pixel = grid column: the voxel itself (what bilinear gives at its centre) */
  return texelFetch(grid, ivec3(ivec2(gl_FragCoord.xy), k), 0).x;
#endif
  float a = texelFetch(grid, ivec3(i0.x, i0.y, k), 0).x;
  float b = texelFetch(grid, ivec3(i1.x, i0.y, k), 0).x;
  float c = texelFetch(grid, ivec3(i0.x, i1.y, k), 0).x;
  float d = texelFetch(grid, ivec3(i1.x, i1.y, k), 0).x;
  return mix(a * (1.0 - f.x) + b * f.x, c * (1.0 - f.x) + d * f.x, f.y);
}

void main()
{
  ivec3 res = textureSize(grid, 0);
  vec2 s = gl_FragCoord.xy * (vec2(res.xy) / image_res);       /* grid coordinates */
  vec2 x = clamp(s - 0.5, vec2(0.0), vec2(res.xy - 1));
  ivec2 i0 = min(ivec2(floor(x)), max(res.xy - 2, ivec2(0)));
  ivec2 i1 = min(i0 + 1, res.xy - 1);
  vec2 f = x - vec2(i0);

  vec2 a = (s / (0.5 * vec2(res.xy)) - 1.0) * tan_xy;
  float length_factor = sqrt(1.0 + dot(a, a));
  ivec2 pixel = ivec2(gl_FragCoord.xy);
  vec3 colour = texelFetch(prev_colour, pixel, 0).rgb;
  vec4 aux = texelFetch(prev_aux, pixel, 0);
  float depth = aux.x;
  float trans = aux.y;
  int begin = trans < TERMINATE_TRANSMITTANCE ? slice_end : slice_begin;
  for (int k = begin; k < slice_end; k++) {
    float t = scale_value(fetch_column(i0, i1, f, k));
#if LUT_ZERO_TRANSPARENT
    if (t <= 0.0) {
      continue; /* below the range and the table starts transparent: nothing to add */
    }
#endif
    float z_front = near * exp(float(k) * log_step);
    float ds = z_front * slice_growth * length_factor;
    vec4 rgba = lut_lookup(t);
    float alpha = 1.0 - pow(max(1.0 - rgba.a, 0.0), ds / unit_length);
    colour += trans * alpha * rgba.rgb;
    trans *= 1.0 - alpha;
    if (depth == BACKGROUND_DEPTH && trans < DEPTH_TRANSMITTANCE) {
      depth = near * exp((float(k) + 0.5) * log_step);
    }
    if (trans < TERMINATE_TRANSMITTANCE) {
      break; /* early ray termination: what is left changes the pixel by < trans */
    }
  }
  frag_colour = vec4(colour, 1.0 - trans);
  frag_aux = vec4(depth, trans, 0.0, 0.0);
}
