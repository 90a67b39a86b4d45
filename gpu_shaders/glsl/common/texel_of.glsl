/* Row index -> texel of a data texture TEX_WIDTH wide (textures.data_texture). */
ivec2 texel_of(int index)
{
  return ivec2(index % TEX_WIDTH, index / TEX_WIDTH);
}
