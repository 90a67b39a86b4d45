/* One instance = one (particle, slice) pair of the pixel-mass rule (RULE_MASS) on the
 * hardware profile (gpu_shaders/device/profile.py): a quad over the part inside the image of
 * the particle's box, every pixel whose area its support reaches at any depth (float64 on
 * the CPU), routed to the pair's slice with gl_Layer (relative to the resident slab) where
 * LAYERED is 1. Each fragment writes the particle's value in the pixel (pixel_mass.glsl,
 * or the atlas) times the slice's share of its mass in depth, computed here once per pair
 * (mass_lines.glsl). The software profile's point-sprite blocks: pixel_mass_vert.glsl. */
void main()
{
  int pid, k;
  vec4 p, depths;   /* the particle's x, y, depth, h; the slice's depths (front ... thickness) */
  pair_of_instance(pid, k, p, depths);
  v_slice_share = depth_share_per_volume(p.xyz, 1.0 / p.w, depths);
  vec4 weights = texelFetch(particle_weight, texel_of(pid), 0);
  v_weights = weights.xy;
  vec4 box = texelFetch(mass_boxes, texel_of(pid), 0);   /* first pixel x, y; width, height */
  /* (clipped to the image like the sprites, so both profiles shade the same pixels) */
  vec2 lo = max(box.xy, vec2(0.0));
  vec2 hi = min(box.xy + box.zw, vec2(grid_res));
  v_box = vec4(lo, hi);
  vec2 s = mix(lo, hi, 0.5 * corner + 0.5);
  gl_Position = vec4(s / grid_res * 2.0 - 1.0, 0.0, 1.0);
#if MASS_TILES
  v_tile = texelFetch(mass_tiles, texel_of(pid), 0).xy - box.xy;   /* -> the tile's texels */
#else   /* no atlas: the values computed per fragment */
  v_centre = p.xyz;
  v_inv_h = 1.0 / p.w;
  v_shares = weights.zw;   /* pixel-mass and centre-ray shares */
#endif
#if LAYERED
  gl_Layer = k - layer_base; /* the slab's texture holds slices layer_base... */
#endif
}
