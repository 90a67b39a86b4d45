/* A rectangle given in the target's pixels (rect = x0, y0, x1, y1 from its bottom-left),
 * mapped to clip space through the target's size; texel runs over the rectangle's pixels
 * (0 .. width, 0 .. height), so it is i + 0.5 at the centre of pixel i. */
void main()
{
  vec2 p = mix(rect.xy, rect.zw, corner);
  texel = corner * (rect.zw - rect.xy);
  gl_Position = vec4(2.0 * p / target_size - 1.0, 0.0, 1.0);
}
