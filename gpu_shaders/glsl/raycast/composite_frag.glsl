/* Premultiplied colour, bilinear when the preview is coarser than the viewport; depth at
 * the volume's half-opacity depth (background: the far plane) mapped through the
 * projection matrix P (p22, p23), so Blender geometry and the volume hide each other. */
void main()
{
  frag_colour = texture(image, uv);
  ivec2 size = textureSize(depth_image, 0);
  ivec2 texel = clamp(ivec2(uv * vec2(size)), ivec2(0), size - 1);
  float z = texelFetch(depth_image, texel, 0).x * depth_unit;
  gl_FragDepth = use_depth != 0 ? clamp(0.5 * (-p22 + p23 / max(z, 1e-30)) + 0.5, 0.0, 1.0)
                                : 0.0;
}
