/* One vertex of a point list = one particle in one block of BLOCK_SLICES slices of the
 * pixel-mass rule (RULE_MASS; gpu_shaders/resample/mass_blocks_plan.py): a point sprite over the
 * particle's box, every pixel whose area its support reaches at any depth (one vertex, not
 * an instanced quad's four: on llvmpipe an instance's vertices run alone, a point list's
 * run in SIMD batches; textures.point_list). Each fragment writes the particle's value in
 * the pixel (pixel_mass.glsl) times each slice's share of its mass in depth (from the
 * shares pass, mass_shares_frag.glsl) into that slice's scratch target: slice i of the
 * block into target i, the block's scratch layer by gl_Layer where LAYERED is 1. */
void main()
{
  /* the particle, the block's first slice, the mask of its slices drawn, its scratch
   * layer */
  int instance = first_instance + gl_VertexID;
  vec4 row = texelFetch(pairs, texel_of(instance), 0);
  int pid = int(row.x);
  v_slice_shares = texelFetch(slice_shares, texel_of(instance), 0);
  v_slice_shares_45 = texelFetch(slice_shares_4_5, texel_of(instance), 0).xy;
  vec4 weights = texelFetch(particle_weight, texel_of(pid), 0);
  v_weights = weights.xy;
  /* the particle's box (float64 on the CPU: the pixels whose area its support reaches,
   * the box its tile was written for) */
  vec4 box = texelFetch(mass_boxes, texel_of(pid), 0);   /* first pixel x, y; width, height */
  v_box = block_sprite(box);
#if MASS_TILES
  v_tile = texelFetch(mass_tiles, texel_of(pid), 0).xy - box.xy;   /* -> the tile's texels */
#else   /* no atlas: the values computed per fragment */
  vec4 p = texelFetch(particle_view, texel_of(pid), 0);     /* x, y, depth, h */
  v_centre = p.xyz;
  v_inv_h = 1.0 / p.w;
  v_shares = weights.zw;   /* pixel-mass and centre-ray shares */
#endif
#if LAYERED
  gl_Layer = int(row.w);
#endif
}
