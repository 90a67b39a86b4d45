/* One fragment = one texel of the pixel-mass atlas (gpu_shaders/resample/pixel_tiles_plan.py): the slot
 * whose K x K tile holds it, that slot's particle, and the pixel of the particle's box the
 * texel stands for; written with the particle's value there (pixel_mass.glsl: its mass in
 * the pixel, blended with the pixel-centre ray's column in the blend band). One quad over
 * each band of equal tiles, not one per particle: on llvmpipe each tiny instanced quad
 * cost about as much to set up as its fragments took. Texels beyond a box keep the
 * clear's 0, the particle's mass there. */
void main()
{
  ivec2 texel = ivec2(gl_FragCoord.xy);
  ivec2 cell = ivec2(texel.x, texel.y - first_row) / tile_size;
  int slot = cell.y * tiles_per_row + cell.x;
  if (cell.x >= tiles_per_row || slot >= tile_count) {   /* (a row's spare texels too) */
    discard;
  }
  int pid = int(texelFetch(tile_particles, texel_of(first_slot + slot), 0).x);
  vec4 box = texelFetch(mass_boxes, texel_of(pid), 0);   /* first pixel x, y; width, height */
  vec2 local = vec2(texel - ivec2(0, first_row) - cell * tile_size);
  if (local.x >= box.z || local.y >= box.w) {
    discard;
  }
  vec4 p = texelFetch(particle_view, texel_of(pid), 0);           /* x, y, depth, h */
  vec2 shares = texelFetch(particle_weight, texel_of(pid), 0).zw;
  frag_mass = vec4(band_pixel_mass(box.xy + local + 0.5, p.xyz, 1.0 / p.w, shares), 0.0, 0.0,
                   0.0);
}
