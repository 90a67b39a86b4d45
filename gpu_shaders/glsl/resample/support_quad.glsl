/* The quad of a ray rule's pair (resample_vert.glsl; needs view_rays.glsl). */
vec4 support_quad(vec2 centre, float radius, float z_lo, float z_hi, float margin)
{
  /* The grid-pixel box (lo in xy, hi in zw) of the rays x = a g(z) that meet a sphere of
   * ``radius`` about ``centre`` (x, y) somewhere between depths z_lo and z_hi:
   * |a g(z) - centre| <= radius, the corners seen from both depths, ``margin`` pixels
   * wider (resample.QUAD_MARGIN: far above rounding, every pixel centre whose ray can
   * meet the support stays inside) */
  float g_lo = plane_scale(z_lo), g_hi = plane_scale(z_hi);
  vec2 a_lo = min((centre - radius) / g_lo, (centre - radius) / g_hi);
  vec2 a_hi = max((centre + radius) / g_lo, (centre + radius) / g_hi);
  vec2 half_res = 0.5 * grid_res;
  return vec4(((a_lo - shift_xy) / tan_xy + 1.0) * half_res - margin,
              ((a_hi - shift_xy) / tan_xy + 1.0) * half_res + margin);
}

vec4 quad_corner(vec4 box)
{
  /* this vertex's corner of the grid-pixel box (lo, hi) in clip space */
  vec2 s = mix(box.xy, box.zw, 0.5 * corner + 0.5);
  return vec4(s / grid_res * 2.0 - 1.0, 0.0, 1.0);
}
