/* The particle's value in one pixel of its box (pixel_mass.glsl: its mass there, blended
 * with the pixel-centre ray's column in the blend band), written to its tile. */
void main()
{
  vec2 pixel = gl_FragCoord.xy + v_pixel_offset;   /* the grid pixel's centre */
  frag_mass = vec4(band_pixel_mass(pixel, v_centre, v_inv_h, v_shares), 0.0, 0.0, 0.0);
}
