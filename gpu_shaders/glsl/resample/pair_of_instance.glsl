/* The (particle, slice) pair of this instance (one row of the pairs texture), for the
 * vertex stages that draw a quad per pair (resample_vert.glsl, pixel_mass_quad_vert.glsl):
 * the particle's plan index and view-space centre and h (x, y, depth, h), and the slice's
 * front, centre, back depth and thickness (float64 on the CPU; row 0 is a ghost). */
void pair_of_instance(out int pid, out int k, out vec4 p, out vec4 depths)
{
  vec2 pair = texelFetch(pairs, texel_of(gl_InstanceID), 0).xy;
  pid = int(pair.x);
  k = int(pair.y);
  p = texelFetch(particle_view, texel_of(pid), 0);
  depths = texelFetch(slice_depths, texel_of(k + 1), 0);
}
