/* One instance = one particle with pixel masses: a quad over its own box, the corner of its
 * K x K tile of the atlas (sph_volume/pixel_tiles.py: box and tile from the CPU, in
 * float64; the tile's texels beyond the box stay 0, the particle's masses there). */
void main()
{
  vec4 row = texelFetch(tile_particles, texel_of(gl_InstanceID), 0);   /* id, box size */
  int pid = int(row.x);
  vec4 p = texelFetch(particle_view, texel_of(pid), 0);     /* x, y, depth, h */
  vec4 tile = texelFetch(mass_tiles, texel_of(pid), 0);     /* box x, y; atlas x, y */
  v_centre = p.xyz;
  v_inv_h = 1.0 / p.w;
  v_shares = texelFetch(particle_weight, texel_of(pid), 0).zw;
  v_pixel_offset = tile.xy - tile.zw;
  vec2 s = tile.zw + (0.5 * corner + 0.5) * row.yz;
  gl_Position = vec4(s / atlas_res * 2.0 - 1.0, 0.0, 1.0);
}
