/* TEXTURED: the texel under the fragment as it is (texelFetch: no filtering, so the bar's
 * pixels reach the target unchanged); else the solid colour. */
void main()
{
#if TEXTURED
  ivec2 size = textureSize(image, 0);
  frag_colour = texelFetch(image, clamp(ivec2(floor(texel)), ivec2(0), size - 1), 0);
#else
  frag_colour = colour;
#endif
}
