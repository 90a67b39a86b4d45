/* The view's rays in the grid's pixel units (both resampling shaders and the pixel-mass
 * tiles' pass): push constants grid_res, tan_xy, shift_xy, perspective. */
float plane_scale(float z)
{
  /* view-space size at depth z of one image-plane unit: z, or 1 when orthographic */
  return mix(1.0, z, perspective);
}

vec2 ray_slope(vec2 pixel)
{
  /* the ray x = a g(z) through a point of the image plane, in pixel units */
  return (pixel / (0.5 * grid_res) - 1.0) * tan_xy + shift_xy;
}
