/* Scene triangles in clip coordinates (computed camera-relative in float64 on the CPU);
 * the view depth rides along and is interpolated perspective-correctly. */
void main()
{
  gl_Position = clip;
  v_depth = view_depth;
}
