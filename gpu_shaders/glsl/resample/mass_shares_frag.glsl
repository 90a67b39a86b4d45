/* One fragment = one pixel-mass instance, a particle in a block of BLOCK_SLICES slices (its
 * row of the instance texture, gpu_shaders/resample/mass_blocks_plan.py): each slice's share of the
 * particle's mass in depth (mass_lines.glsl), 0 for the slices its pairs do not name; read
 * by the instance's vertex (pixel_mass_vert.glsl). Computed in its own pass because on
 * llvmpipe a vertex of an instanced draw runs alone, and a fragment pass runs many rows at
 * once: in the vertex stage the shares took 60% of the pixel-mass draws' time. */
float slice_share(vec4 p, int first, int drawn, int i)
{
  /* slice first + i's share, 0 where the instance's pairs do not name it; the slice's
   * front, centre, back depth and thickness (float64 on the CPU; row 0 is a ghost) */
  if (((drawn >> i) & 1) == 0) {
    return 0.0;
  }
  return depth_share_per_volume(p.xyz, 1.0 / p.w,
                                texelFetch(slice_depths, texel_of(first + i + 1), 0));
}

void main()
{
  vec4 row = texelFetch(pairs, ivec2(gl_FragCoord.xy), 0);   /* zeros past the rows */
  int first = int(row.y);
  int drawn = int(row.z);
  vec4 p = texelFetch(particle_view, texel_of(int(row.x)), 0);   /* x, y, depth, h */
  /* (one call per slice, not a loop over an array: llvmpipe keeps such arrays in memory) */
  shares = vec4(slice_share(p, first, drawn, 0), slice_share(p, first, drawn, 1),
                slice_share(p, first, drawn, 2), slice_share(p, first, drawn, 3));
  shares_4_5 = vec4(slice_share(p, first, drawn, 4), slice_share(p, first, drawn, 5), 0.0,
                   0.0);
}
