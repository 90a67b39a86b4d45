/* One instance = one (particle, slice) pair of the pixel-mass rule (RULE_MASS): a quad over
 * the particle's box, every pixel whose area its support reaches at any depth (the rule
 * draws the particle's value in the pixel, pixel_mass.glsl, times the slice's share of its
 * mass in depth, computed here once per vertex: mass_lines.glsl). Routed to the slice
 * with gl_Layer (relative to the resident slab) where LAYERED is 1. */
void main()
{
  vec2 pair = texelFetch(pairs, texel_of(gl_InstanceID), 0).xy;
  int pid = int(pair.x);
  int k = int(pair.y);
  vec4 p = texelFetch(particle_view, texel_of(pid), 0);     /* x, y, depth, h */
  float inv_h = 1.0 / p.w;
  /* front, centre, back depth and thickness (float64 on the CPU); row 0 is a ghost */
  vec4 depths = texelFetch(slice_depths, texel_of(k + 1), 0);
  vec4 weights = texelFetch(particle_weight, texel_of(pid), 0);
  v_weights = weights.xy * depth_share_per_volume(p.xyz, inv_h, depths);
  /* the particle's box (float64 on the CPU: the pixels whose area its support reaches,
   * the box its tile was written for) */
  vec4 box = texelFetch(mass_boxes, texel_of(pid), 0);   /* first pixel x, y; width, height */
  gl_Position = quad_corner(vec4(box.xy, box.xy + box.zw));
#if MASS_TILES
  v_tile = texelFetch(mass_tiles, texel_of(pid), 0).xy - box.xy;   /* -> the tile's texels */
#else   /* no atlas: the values computed per fragment */
  v_centre = p.xyz;
  v_inv_h = inv_h;
  v_shares = weights.zw;   /* pixel-mass and centre-ray shares */
#endif
#if LAYERED
  gl_Layer = k - layer_base; /* the slab's texture holds slices layer_base... */
#endif
}
