/* A slab layer's pixel-mass sums from the scratch: slice i of a block is target i, the
 * block's layer its place in the window (gpu_shaders/resample/mass_blocks_plan.py). */
void main()
{
  ivec3 texel = ivec3(ivec2(gl_FragCoord.xy), (v_layer / BLOCK_SLICES) % window_blocks);
  int target = v_layer % BLOCK_SLICES;
  vec3 sum;   /* (the depth moment in z where the scratch has it; 0 in RG32F) */
  if (target == 0) {
    sum = texelFetch(block_target0, texel, 0).xyz;
  }
  else if (target == 1) {
    sum = texelFetch(block_target1, texel, 0).xyz;
  }
  else if (target == 2) {
    sum = texelFetch(block_target2, texel, 0).xyz;
  }
  else if (target == 3) {
    sum = texelFetch(block_target3, texel, 0).xyz;
  }
  else if (target == 4) {
    sum = texelFetch(block_target4, texel, 0).xyz;
  }
  else {
    sum = texelFetch(block_target5, texel, 0).xyz;
  }
  if (sum == vec3(0.0)) {
    discard;   /* (adding zero changes nothing) */
  }
  frag_sum = vec4(sum, 0.0);
}
