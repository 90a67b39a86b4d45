/* Direct volume rendering along one pixel's column of the perspective grid, one depth slab
 * at a time: colour, transmittance and depth so far come in from the previous slab
 * (prev_colour, prev_aux), slices [slice_begin, slice_end) are added, the sum goes out.
 * Front to back over the slices; each slice is the ray segment between its edges, sampled
 * at its centre plane (bilinear in x and y from texel fetches, exact at voxel centres),
 * mapped through the transfer function and composited in optical depth: the table's
 * opacity A per unit_length becomes the increment dtau = -ln(1 - A) ds / unit_length
 * (with series where A or dtau is tiny, so nothing is lost to 1 - A rounding), tau is
 * summed with a compensation term, and T = exp(-tau); the ray stops once T is below
 * TERMINATE_TRANSMITTANCE. Slice depths come from a texture computed in float64 (texel
 * k + 1: front, centre, back, thickness). Twin of sph_volume.reference.raycast_grid.
 *
 * DVR (0/1) and ISO_COUNT (0..4) select direct volume rendering, iso-surfaces or both
 * (hybrid: each surface is composited where the ray crosses it, in depth order with the
 * volume). A crossing is found between consecutive samples and refined linearly; its
 * normal is the view-space gradient: central differences across the grid in x and y, and
 * along the column in depth over the true distance between the log-spaced slices, turned
 * into d/dz at fixed x, y by the chain rule (the column is a ray: x = a_x z). */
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

float field_value(vec2 sums)
{
#if NORMALISE
  /* Shepard: the field divided by the kernel-weight sum (grid units: field / field_scale) */
  return sums.y > 0.0 ? sums.x / (sums.y * weight_scale) : 0.0;
#else
  return sums.x;
#endif
}

vec4 slice_depth(int k)
{
  int i = k + 1;   /* row 0 is the ghost slice in front of slice 0 */
  return texelFetch(slice_depths, ivec2(i % TEX_WIDTH, i / TEX_WIDTH), 0);
}

float optical_depth(float opacity, float ratio)
{
  /* -ln(1 - A) * ratio, accurate for tiny A (where 1 - A rounds) and capped for A = 1 */
  float a = clamp(opacity, 0.0, 1.0);
  float per_unit = a < 1e-2 ? a * (1.0 + a * (0.5 + a * (1.0 / 3.0 + 0.25 * a)))
                            : -log(max(1.0 - a, 1e-30));
  return per_unit * ratio;
}

float one_minus_exp(float x)
{
  /* 1 - exp(-x) without cancellation for small x */
  return x < 1e-3 ? x * (1.0 - x * (0.5 - x / 6.0)) : 1.0 - exp(-x);
}

void add_optical_depth(inout vec2 tau, float dtau)
{
  /* compensated (Kahan) sum: thousands of tiny increments keep their digits */
  float y = dtau - tau.y;
  float t = tau.x + y;
  tau.y = (t - tau.x) - y;
  tau.x = t;
}

float fetch_column(ivec2 i0, ivec2 i1, vec2 f, int slice)
{
  int k = slice - layer_base;
#if SAME_RES
  /* image pixel = grid column: the voxel itself (what bilinear gives at its centre) */
  return field_value(texelFetch(grid, ivec3(ivec2(gl_FragCoord.xy), k), 0).xy);
#endif
  vec2 a = texelFetch(grid, ivec3(i0.x, i0.y, k), 0).xy;
  vec2 b = texelFetch(grid, ivec3(i1.x, i0.y, k), 0).xy;
  vec2 c = texelFetch(grid, ivec3(i0.x, i1.y, k), 0).xy;
  vec2 d = texelFetch(grid, ivec3(i1.x, i1.y, k), 0).xy;
  return field_value(mix(a * (1.0 - f.x) + b * f.x, c * (1.0 - f.x) + d * f.x, f.y));
}

#if ISO_COUNT > 0
float value_at(vec2 s, int slice)
{
  /* bilinear (clamped) at grid coordinates s of a resident slice (ghosts included) */
  ivec3 res = textureSize(grid, 0);
  int k = clamp(slice - layer_base, 0, res.z - 1);
  vec2 x = clamp(s - 0.5, vec2(0.0), vec2(res.xy - 1));
  ivec2 i0 = min(ivec2(floor(x)), max(res.xy - 2, ivec2(0)));
  ivec2 i1 = min(i0 + 1, res.xy - 1);
  vec2 f = x - vec2(i0);
  vec2 a = texelFetch(grid, ivec3(i0.x, i0.y, k), 0).xy;
  vec2 b = texelFetch(grid, ivec3(i1.x, i0.y, k), 0).xy;
  vec2 c = texelFetch(grid, ivec3(i0.x, i1.y, k), 0).xy;
  vec2 d = texelFetch(grid, ivec3(i1.x, i1.y, k), 0).xy;
  return field_value(mix(a * (1.0 - f.x) + b * f.x, c * (1.0 - f.x) + d * f.x, f.y));
}

vec3 view_gradient(vec2 s, int k, vec2 slope)
{
  vec2 res = vec2(textureSize(grid, 0).xy);
  float z = slice_depth(k).y;
  vec2 width = 2.0 * mix(1.0, z, perspective) * tan_xy / res;  /* voxel size across, at z */
  float gx = (value_at(s + vec2(1.0, 0.0), k) - value_at(s - vec2(1.0, 0.0), k)) / (2.0 * width.x);
  float gy = (value_at(s + vec2(0.0, 1.0), k) - value_at(s - vec2(0.0, 1.0), k)) / (2.0 * width.y);
  float z_prev = slice_depth(k - 1).y;
  float z_next = slice_depth(k + 1).y;
  float along = (value_at(s, k + 1) - value_at(s, k - 1)) / (z_next - z_prev);
  return vec3(gx, gy, along - (gx * slope.x + gy * slope.y) * perspective);  /* ortho: x fixed */
}
#endif

void main()
{
  ivec3 res = textureSize(grid, 0);
  vec2 s = gl_FragCoord.xy * (vec2(res.xy) / image_res);       /* grid coordinates */
  vec2 x = clamp(s - 0.5, vec2(0.0), vec2(res.xy - 1));
  ivec2 i0 = min(ivec2(floor(x)), max(res.xy - 2, ivec2(0)));
  ivec2 i1 = min(i0 + 1, res.xy - 1);
  vec2 f = x - vec2(i0);

  /* the ray x = a g(z), g = z (pinhole) or 1 (orthographic: parallel rays) */
  vec2 a = (s / (0.5 * vec2(res.xy)) - 1.0) * tan_xy + shift_xy;
  float length_factor = sqrt(1.0 + perspective * dot(a, a));
  ivec2 pixel = ivec2(gl_FragCoord.xy);
  vec3 colour = texelFetch(prev_colour, pixel, 0).rgb;
  vec4 aux = texelFetch(prev_aux, pixel, 0);
  float depth = aux.x;
  float trans = aux.y;
  vec2 tau = aux.zw;   /* optical depth so far and its compensation term */
  int begin = trans < TERMINATE_TRANSMITTANCE ? slice_end : slice_begin;
#if ISO_COUNT > 0
  vec3 ray_dir = normalize(vec3(a * perspective, 1.0));
  float previous = fetch_column(i0, i1, f, max(begin - 1, 0));
#endif
  for (int k = begin; k < slice_end; k++) {
    float v = fetch_column(i0, i1, f, k);
#if ISO_COUNT > 0
    if (k > 0 && v != previous) {
      bool rising = v > previous;
      for (int m = 0; m < ISO_COUNT; m++) {
        int n = rising ? m : ISO_COUNT - 1 - m;   /* crossings in the order the ray meets them */
        float iso = texelFetch(iso_table, 2 * n, 0).x;
        if ((previous - iso) * (v - iso) > 0.0 || (previous == iso)) {
          continue;
        }
        float frac = (iso - previous) / (v - previous);
        int k_near = frac < 0.5 ? k - 1 : k;
        vec3 normal = normalize(-view_gradient(s, k_near, a));
        vec4 surface = texelFetch(iso_table, 2 * n + 1, 0);
        float light = AMBIENT + (1.0 - AMBIENT) * abs(dot(normal, ray_dir));
        colour += trans * surface.a * surface.rgb * light;
        add_optical_depth(tau, optical_depth(surface.a, 1.0));
        trans = exp(-tau.x);
        if (depth == BACKGROUND_DEPTH && trans < DEPTH_TRANSMITTANCE) {
          /* between the two slice centres, geometrically like the slices themselves */
          float z0 = slice_depth(k - 1).y;
          depth = z0 * exp(frac * log(slice_depth(k).y / z0));
        }
      }
    }
    previous = v;
#endif
#if DVR
    float t = scale_value(v);
#if LUT_ZERO_TRANSPARENT
    if (t <= 0.0) {
      continue; /* below the range and the table starts transparent: nothing to add */
    }
#endif
    vec4 slice = slice_depth(k);
    float ds = slice.w * length_factor;
    vec4 rgba = lut_lookup(t);
    float dtau = optical_depth(rgba.a, ds / unit_length);
    colour += trans * one_minus_exp(dtau) * rgba.rgb;
    add_optical_depth(tau, dtau);
    trans = exp(-tau.x);
    if (depth == BACKGROUND_DEPTH && trans < DEPTH_TRANSMITTANCE) {
      depth = slice.y;
    }
#endif
    if (trans < TERMINATE_TRANSMITTANCE) {
      break; /* early ray termination: what is left changes the pixel by < trans */
    }
  }
  frag_colour = vec4(colour, 1.0 - trans);
  frag_aux = vec4(depth, trans, tau);
}
