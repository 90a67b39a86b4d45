/* One fragment = one pixel-mass instance, a particle in a block of BLOCK_SLICES slices (its
 * row of the instance texture, sph_volume/mass_blocks.py): each slice's share of the
 * particle's mass in depth (mass_lines.glsl), 0 for the slices its pairs do not name; read
 * by the instance's vertex (pixel_mass_vert.glsl). Computed in its own pass because on
 * llvmpipe a vertex of an instanced draw runs alone, and a fragment pass runs many rows at
 * once: in the vertex stage the shares took 60% of the pixel-mass draws' time. */
void main()
{
  vec4 row = texelFetch(pairs, ivec2(gl_FragCoord.xy), 0);   /* zeros past the rows */
  int pid = int(row.x);
  int first = int(row.y);
  int drawn = int(row.z);
  vec4 p = texelFetch(particle_view, texel_of(pid), 0);     /* x, y, depth, h */
  float inv_h = 1.0 / p.w;
  float share[BLOCK_SLICES];
  for (int i = 0; i < BLOCK_SLICES; i++) {
    /* front, centre, back depth and thickness (float64 on the CPU); row 0 is a ghost */
    share[i] = ((drawn >> i) & 1) == 0 ? 0.0 :
        depth_share_per_volume(p.xyz, inv_h, texelFetch(slice_depths,
                                                        texel_of(first + i + 1), 0));
  }
  shares = vec4(share[0], share[1], share[2], share[3]);
  shares_45 = vec4(share[4], share[5], 0.0, 0.0);
}
