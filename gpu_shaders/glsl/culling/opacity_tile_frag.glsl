/* One texel per TILE x TILE block of pixels: the largest transmittance (.y of the ray
 * caster's aux target) in the block, pixels outside the image skipped (they count as
 * opaque, T = 0). A block is opaque (T < threshold at every pixel) exactly when this
 * maximum is below the threshold: the opacity mipmap's level log2(TILE), on the GPU.
 * STOP: a pixel whose scene surface is at or in front of ``front`` (the next slab's near
 * edge) is opaque from there on, whatever its T. */
void main()
{
  ivec2 size = textureSize(aux_image, 0);
  ivec2 origin = ivec2(gl_FragCoord.xy) * TILE;
  float most = 0.0;
  for (int j = 0; j < TILE; j++) {
    for (int i = 0; i < TILE; i++) {
      ivec2 p = origin + ivec2(i, j);
      if (p.x < size.x && p.y < size.y) {
#if STOP
        if (texelFetch(stop_depth, p, 0).x <= front) {
          continue;
        }
#endif
        most = max(most, texelFetch(aux_image, p, 0).y);
      }
    }
  }
  frag_max = vec4(most, 0.0, 0.0, 0.0);
}
