/* One instance = one (particle, slice) pair of a ray rule: a quad over every pixel whose
 * ray can meet the particle's support inside the slice's depth interval [z0, z1] (point
 * sampling: its centre plane; the Gauss rules: between their outer nodes' planes), routed
 * to that slice with gl_Layer (relative to the resident slab) where LAYERED is 1; where it
 * is 0 the draw's framebuffer is that one slice's layer. (The pixel-mass rule's pairs:
 * pixel_mass_vert.glsl.)
 * Pair and particle data come from RGBA32F/RG32F textures TEX_WIDTH wide; slice depths
 * (front, centre, back) were computed in float64 on the CPU. */
void main()
{
  int pid, k;
  vec4 p, depths;   /* the particle's x, y, depth, h; the slice's depths (front ... thickness) */
  pair_of_instance(pid, k, p, depths);
  float inv_h = 1.0 / p.w;
#if RAW_PAIR
  v_centre = p.xyz;
  v_inv_h = inv_h;
  v_depths = depths;
#endif
  /* the ray rules' share of the weights: all, or an "area"-band particle's rest beside
   * its pixel-mass share z (footprint.ray_rule_shares) */
  vec4 weights = texelFetch(particle_weight, texel_of(pid), 0);
  v_weights = weights.xy * (1.0 - weights.z);
#if SEGMENT_RULE   /* segment_average's, in units of h */
  v_ray_centre = vec3(p.xy, plane_scale(p.z)) * inv_h;
  vec2 faces = (depths.xz - p.z) * inv_h;   /* the slice's, depth from the centre */
  v_faces = faces;
#endif
  float R = SUPPORT * p.w;
#if RULE == RULE_POINT   /* the centre plane only */
  float z_lo = depths.y, z_hi = depths.y;
#elif RULE == RULE_GAUSS2 || RULE == RULE_GAUSS3
  /* the outer Gauss nodes' planes: w is sampled nowhere else, so a ray that meets the
   * support only between them and the faces adds nothing */
  vec3 nodes = gauss_nodes(faces);   /* (gauss_nodes.glsl) */
  float z_lo = p.z + nodes.x * p.w, z_hi = p.z + nodes.z * p.w;
#else
  float z_lo = depths.x, z_hi = depths.z;
#endif
  float dz = max(max(z_lo - p.z, p.z - z_hi), 0.0);         /* nearest depth of the slice */
  float radius = sqrt(max(R * R - dz * dz, 0.0));
  gl_Position = quad_corner(support_quad(p.xy, radius, z_lo, z_hi, quad_margin));
#if LAYERED
  gl_Layer = k - layer_base; /* the slab's texture holds slices layer_base... */
#endif
}
