/* The pixel-mass rule's one-axis tables (footprint.line_tables, sampler line_tables) and
 * a slice's share of a particle's mass in depth. */
float line_table(int row, float u)
{
  /* row 0 the kernel's mass beyond u >= 0 along one axis (a tail, so that far-out shares
   * keep their digits: 1 - C would cancel), row 1 its whole column at distance u */
  float x = min(u, SUPPORT) / SUPPORT * float(CDF_NODES - 1);
  int i = min(int(x), CDF_NODES - 2);
  vec2 q = texelFetch(line_tables, ivec2(i, row), 0).xy;   /* node i and i + 1 */
  return mix(q.x, q.y, x - float(i));
}

float share(float lo, float hi)
{
  /* the kernel's mass between lo and hi (units of h) along one axis */
  if (lo >= 0.0) {
    return line_table(0, lo) - line_table(0, hi);
  }
  if (hi <= 0.0) {
    return line_table(0, -hi) - line_table(0, -lo);
  }
  return 1.0 - line_table(0, -lo) - line_table(0, hi);
}

float depth_share_per_volume(vec3 centre, float inv_h, vec4 depths)
{
  /* the slice's share of the mass in depth over the pixel's cross-section at the
   * particle's depth (across^2 z^2 / L across the ray) times the ray's path in the slice
   * (thickness L): times the pixel's mass, the column the ray caster sums (value x
   * thickness x L) is then the mass in the pixel over its cross-section, the
   * pixel-averaged column of the particle (in units of h, whose h^3 the weights hold) */
  float pz = share((depths.x - centre.z) * inv_h, (depths.z - centre.z) * inv_h);
  vec2 across = 2.0 * tan_xy / grid_res;
  float z = plane_scale(centre.z) * inv_h;
  float thickness = depths.w * inv_h;   /* not back - front: float32 depths cancel */
  return pz / (across.x * across.y * z * z * thickness);
}
