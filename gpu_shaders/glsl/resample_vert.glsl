/* One instance = one (particle, slice) pair: a quad that covers the circle where the
 * particle's support sphere cuts the slice's centre plane, routed to that slice with
 * gl_Layer (relative to the resident slab) where LAYERED is 1; where it is 0 the draw's
 * framebuffer is that one slice's layer. Pair and particle data come from RGBA32F/RG32F textures TEX_WIDTH wide. */
ivec2 texel_of(int index)
{
  return ivec2(index % TEX_WIDTH, index / TEX_WIDTH);
}

void main()
{
  vec2 pair = texelFetch(pairs, texel_of(gl_InstanceID + pair_base), 0).xy;
  int pid = int(pair.x);
  int k = int(pair.y);
  vec4 p = texelFetch(particle_view, texel_of(pid), 0);     /* x, y, depth, h */
  v_weights = texelFetch(particle_weight, texel_of(pid), 0).xy;
  v_centre = p.xyz;
  v_inv_h = 1.0 / p.w;

  float z = near * exp((float(k) + 0.5) * log_step);          /* slice centre depth */
  v_slice_depth = z;
  float R = SUPPORT * p.w;
  float dz = p.z - z;
  float radius = sqrt(max(R * R - dz * dz, 0.0));
  vec2 half_res = 0.5 * grid_res;
  vec2 to_grid = half_res / (z * tan_xy);                    /* view units -> voxels */
  vec2 centre = p.xy * to_grid + half_res;
  /* one voxel of margin: every voxel centre inside the circle lies inside the quad */
  vec2 extent = radius * to_grid + 1.0;
  vec2 s = centre + corner * extent;
  gl_Position = vec4(s / grid_res * 2.0 - 1.0, 0.0, 1.0);
#if LAYERED
  gl_Layer = k - layer_base; /* the slab's texture holds slices layer_base... */
#endif
}
