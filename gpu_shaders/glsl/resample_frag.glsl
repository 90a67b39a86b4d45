/* The kernel's share of this voxel, accumulated additively (blend ONE, ONE) into the slice:
 * R = sum A m/rho <W>, G = sum m/rho <W> (the 1/h^3 of W is folded into the weights).
 * RULE (one shader per rule; the CPU picks each pair's, sph_volume/footprint.py):
 *  POINT      W at the voxel centre (point sampling; also the midpoint rule of a depth
 *             average where the slice is much thinner than h);
 *  GAUSS2, GAUSS3  W averaged along the pixel-centre ray over the slice's depth interval
 *             by 2- or 3-node Gauss-Legendre (short segments: a difference of G would
 *             cancel in float32);
 *  COLUMN     that average from the closed-form partial column G (partial_column.glsl):
 *             (G(s1) - G(s0)) / (s1 - s0);
 *  MASS       the particle's mass in the pixel (the kernel's projection along the ray
 *             integrated over the pixel, from the 2D cumulative table P) times the
 *             slice's share of its mass along depth (marginal tails), scaled so that
 *             each pixel's column is that mass over the pixel's cross-section: the
 *             image keeps the mass exactly and shows each pixel's average column. A
 *             particle in the blend band (pixel-mass share under 1) gets the rest of its
 *             weight in the same fragments along the pixel-centre ray, by the ray rule
 *             BLEND of its segment (its quad holds the ray rules'): one pass, not two
 *             rules drawing the same pairs.
 *             With MASS_TILES the pixel masses were computed once per particle into an
 *             atlas (sph_volume/pixel_tiles.py) and the slice's share once per pair. */
float kernel_at(float beta2, float sigma)
{
  return kernel_w(sqrt(beta2 + sigma * sigma));
}

#if SEGMENT_RULE
/* average of w along the ray x = a g(z) between the slice's depths, lengths in units of h,
 * by SEGMENT_RULE (a ray rule's own, or the blend band's BLEND in RULE_MASS; 0: none) */
float segment_average(vec2 a)
{
  /* (in units of h throughout, from the pair's v_ray_centre and v_faces: what does not
   * depend on the pixel is done once per pair, in the vertex shader) */
  vec2 slope = a * perspective;                 /* dx/dz along the ray */
  float L2 = 1.0 + dot(slope, slope);
  float inv_L = inversesqrt(L2);                /* (one op where sqrt and a division were) */
  vec2 D = v_ray_centre.xy - a * v_ray_centre.z;  /* particle's offset from the ray */
  float s_c = dot(slope, D) * inv_L;            /* closest approach along the ray */
  float beta2 = max(dot(D, D) - s_c * s_c, 0.0);
  if (beta2 >= SUPPORT * SUPPORT) {
    return 0.0;
  }
  vec2 sigma = v_faces * (L2 * inv_L) - s_c;    /* the slice's faces along the ray */
  float sigma0 = sigma.x, sigma1 = sigma.y;
  float mid = 0.5 * (sigma0 + sigma1);
#if SEGMENT_RULE == RULE_COLUMN   /* (segments over GAUSS3_BELOW h long: no cancellation) */
  /* only the segment's part inside the support: exactly 0 where the ray misses it in this
   * slice (whatever the quad's margin) */
  float chord = sqrt(SUPPORT * SUPPORT - beta2);
  float lo = max(sigma0, -chord), hi = min(sigma1, chord);
  if (hi <= lo) {
    return 0.0;
  }
  return column_between(beta2, lo, hi) / (sigma1 - sigma0);
#elif SEGMENT_RULE == RULE_GAUSS3   /* 5/18, 8/18, 5/18 (no division). Nodes outside the
                                     * support add exactly 0; clipping measured no closer */
  float x = 0.3872983346207417 * (sigma1 - sigma0);
  return 0.2777777777777778 * (kernel_at(beta2, mid - x) + kernel_at(beta2, mid + x))
         + 0.4444444444444444 * kernel_at(beta2, mid);
#else   /* GAUSS2 (a blend-band particle's segments under MIDPOINT_BELOW too: as close):
         * the nodes' weights over the segment's length, 1/2, 1/2 */
  float x = 0.2886751345948129 * (sigma1 - sigma0);
  return 0.5 * (kernel_at(beta2, mid - x) + kernel_at(beta2, mid + x));
#endif
}
#endif


void main()
{
  vec2 pixel = gl_FragCoord.xy;
#if RULE == RULE_POINT
  vec2 a = ray_slope(pixel);   /* the pixel-centre ray */
  float q = length(vec3(a * spread(v_depths.y), v_depths.y) - v_centre) * v_inv_h;
  if (q >= SUPPORT) {
    discard;
  }
  float w = kernel_w(q);
#elif RULE == RULE_GAUSS2 || RULE == RULE_GAUSS3 || RULE == RULE_COLUMN
  float w = segment_average(ray_slope(pixel));
#else
#if MASS_TILES   /* the pixel's mass from the particle's tile (pixel_tiles_frag.glsl) */
  float w = texelFetch(pixel_masses, ivec2(pixel + v_tile), 0).x * v_depth_share;
#else   /* no atlas (too many particles for one): the pixel's mass computed here */
  float w = lateral_mass(pixel, v_centre, v_inv_h)
            * depth_share_per_volume(v_centre, v_inv_h, v_depths);
#endif
#if BLEND   /* the blend band: the rest along the pixel-centre ray, by the BLEND rule */
  w = v_mass_share * w + (1.0 - v_mass_share) * segment_average(ray_slope(pixel));
#endif
#endif
  if (w <= 0.0) {
    discard;
  }
  frag_sum = vec4(v_weights * w, 0.0, 0.0);
}
