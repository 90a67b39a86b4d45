/* A full-screen triangle pair; the fragment shaders work from gl_FragCoord. */
void main()
{
  gl_Position = vec4(corner, 0.0, 1.0);
}
