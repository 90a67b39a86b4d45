/* Adding the pixel-mass blocks' scratch into the slab (gpu_shaders/resample/mass_blocks.py): one
 * instance per slab layer, a quad over the box of the pixels its block's particles reach
 * (an empty one for a block without them). */
void main()
{
  v_layer = first_layer + gl_InstanceID;   /* from the slab's first resident slice */
  vec4 box = texelFetch(block_boxes, texel_of(v_layer / BLOCK_SLICES - first_block), 0);
  vec2 s = mix(box.xy, box.zw, 0.5 * corner + 0.5);
  gl_Position = vec4(s / grid_res * 2.0 - 1.0, 0.0, 1.0);
#if LAYERED
  gl_Layer = layer_offset + v_layer;   /* this dataset's layers of the slab texture */
#endif
}
