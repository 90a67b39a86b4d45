/* One instance = one (particle, slice) pair of the pixel-mass rule (RULE_MASS): a quad over
 * every pixel whose area the particle's support reaches, at any depth (the rule draws the
 * particle's value in the pixel, pixel_mass.glsl, times the slice's share of its mass in
 * depth, computed here once per vertex: mass_lines.glsl). Routed to the slice with
 * gl_Layer (relative to the resident slab) where LAYERED is 1. */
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
#if MASS_TILES
  /* the particle's box and tile (float64 on the CPU: the box its tile was written for) */
  vec4 tile = texelFetch(mass_tiles, texel_of(pid), 0);           /* box x, y; atlas x, y */
  vec2 extent = texelFetch(mass_extents, texel_of(pid), 0).xy;    /* box width, height */
  v_tile = tile.zw - tile.xy;
  gl_Position = quad_corner(vec4(tile.xy, tile.xy + extent));
#else   /* no atlas: the values computed per fragment, over the support's whole depth */
  v_centre = p.xyz;
  v_inv_h = inv_h;
  v_shares = weights.zw;   /* pixel-mass and centre-ray shares */
  float R = SUPPORT * p.w;
  gl_Position = quad_corner(support_quad(p.xy, R, max(p.z - R, 0.5 * p.z), p.z + R,
                                         quad_margin));
#endif
#if LAYERED
  gl_Layer = k - layer_base; /* the slab's texture holds slices layer_base... */
#endif
}
