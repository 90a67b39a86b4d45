/* The Gauss-Legendre nodes' depth planes of a slice whose faces are ``faces`` (depth from
 * the particle's centre, units of h): the outer ones in x and z, GAUSS2's second in y
 * (= z), GAUSS3's middle one in y. The per-pair vertex shader (resample_vert.glsl) and the
 * blocks' fragments (resample_frag.glsl, RAY_BLOCKS) take them alike. */
vec3 gauss_nodes(vec2 faces)
{
  float node = SEGMENT_RULE == RULE_GAUSS3 ? 0.3872983346207417 : 0.2886751345948129;
  return 0.5 * (faces.x + faces.y)
         + vec3(-node, SEGMENT_RULE == RULE_GAUSS3 ? 0.0 : node, node) * (faces.y - faces.x);
}
