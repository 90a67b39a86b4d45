/* Full-screen quad with texture coordinates, for compositing the volume into a viewport. */
void main()
{
  uv = corner * 0.5 + 0.5;
  gl_Position = vec4(corner, 0.0, 1.0);
}
