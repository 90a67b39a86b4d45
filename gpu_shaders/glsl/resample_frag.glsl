/* Kernel weight of one particle at this voxel's centre, accumulated additively
 * (blend ONE, ONE) into the slice: R = sum A m/rho W, G = sum m/rho W. */
void main()
{
  vec2 half_res = 0.5 * grid_res;
  vec2 xy = (gl_FragCoord.xy / half_res - 1.0) * v_slice_depth * tan_xy;
  vec3 d = vec3(xy, v_slice_depth) - v_centre;
  float q = length(d) * v_inv_h;
  if (q >= SUPPORT) {
    discard;
  }
  float w = kernel_w(q);
  frag_sum = vec4(v_weights * w, 0.0, 0.0);
}
