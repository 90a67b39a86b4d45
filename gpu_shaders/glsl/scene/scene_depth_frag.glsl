/* The nearest surface's view depth (the depth test keeps the nearest fragment). */
void main()
{
  frag_depth = vec4(v_depth, 0.0, 0.0, 1.0);
}
