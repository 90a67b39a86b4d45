/* The particle's mass in one pixel of its box (pixel_mass.glsl), written to its tile. */
void main()
{
  vec2 pixel = gl_FragCoord.xy + v_pixel_offset;   /* the grid pixel's centre */
  frag_mass = vec4(lateral_mass(pixel, v_centre, v_inv_h), 0.0, 0.0, 0.0);
}
