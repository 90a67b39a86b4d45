/* One instance = one particle with pixel masses: a quad over its K x K tile of the atlas
 * (sph_volume/pixel_tiles.py: box and tile from the CPU, in float64). */
void main()
{
  int pid = int(texelFetch(tile_particles, texel_of(gl_InstanceID), 0).x);
  vec4 p = texelFetch(particle_view, texel_of(pid), 0);     /* x, y, depth, h */
  vec4 tile = texelFetch(mass_tiles, texel_of(pid), 0);     /* box x, y; atlas x, y */
  v_centre = p.xyz;
  v_inv_h = 1.0 / p.w;
  v_pixel_offset = tile.xy - tile.zw;
  vec2 s = tile.zw + (0.5 * corner + 0.5) * float(tile_size);
  gl_Position = vec4(s / atlas_res * 2.0 - 1.0, 0.0, 1.0);
}
