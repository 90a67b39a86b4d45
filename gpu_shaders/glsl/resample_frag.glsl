/* The kernel's share of this voxel, accumulated additively (blend ONE, ONE) into the slice:
 * R = sum A m/rho <W>, G = sum m/rho <W> (the 1/h^3 of W is folded into the weights).
 * RULE (one shader per rule; the CPU picks each particle's, sph_volume/footprint.py):
 *  0 POINT    W at the voxel centre (point sampling; also the midpoint rule of a depth
 *             average where the slice is much thinner than h);
 *  1 SIMPSON  W averaged along the pixel-centre ray over the slice's depth interval, by
 *             Simpson's rule (short segments: a table difference would cancel in float32);
 *  2 TABLE    that average from the partial-column table G: (G(s1) - G(s0)) / (s1 - s0);
 *  3 MASS     the particle's mass in the pixel (the kernel's projection along the ray
 *             integrated over the pixel, from the 2D cumulative table P) times the
 *             slice's share of its mass along depth (marginal tails), scaled so that
 *             each pixel's column is that mass over the pixel's cross-section: the
 *             image keeps the mass exactly and shows each pixel's average column.
 *             With MASS_TILES the pixel masses were computed once per particle into an
 *             atlas (sph_volume/pixel_tiles.py) and the slice's share once per pair. */
float kernel_at(float beta2, float sigma)
{
  return kernel_w(sqrt(beta2 + sigma * sigma));
}

#if RULE == 2
float table_g(float sigma, float beta)
{
  /* bilinear from texel fetches: a sampler's own filtering is 8-bit on many GPUs */
  vec2 x = vec2(min(abs(sigma), SUPPORT), min(beta, SUPPORT)) / SUPPORT
           * vec2(SIGMA_NODES - 1, BETA_NODES - 1);
  ivec2 i = min(ivec2(x), ivec2(SIGMA_NODES - 2, BETA_NODES - 2));
  vec2 f = x - vec2(i);
  vec4 q = texelFetch(column_table, i, 0);   /* its four corners (neighbour-packed) */
  return sign(sigma) * mix(mix(q.x, q.y, f.x), mix(q.z, q.w, f.x), f.y);
}
#endif

#if RULE == 1 || RULE == 2
/* average of w along the ray x = a g(z) between the slice's depths, lengths in units of h */
float segment_average(vec2 a)
{
  vec2 slope = a * perspective;                 /* dx/dz along the ray */
  float L = sqrt(1.0 + dot(slope, slope));
  vec2 D = v_centre.xy - a * spread(v_centre.z);  /* particle's offset from the ray */
  float s_c = dot(slope, D) / L;                /* closest approach along the ray */
  float beta2 = max(dot(D, D) - s_c * s_c, 0.0) * v_inv_h * v_inv_h;
  if (beta2 >= SUPPORT * SUPPORT) {
    return 0.0;
  }
  float sigma0 = ((v_depths.x - v_centre.z) * L - s_c) * v_inv_h;
  float sigma1 = ((v_depths.z - v_centre.z) * L - s_c) * v_inv_h;
#if RULE == 2   /* (chosen per pair: sigma1 - sigma0 >= SIMPSON_BELOW, no cancellation) */
  /* only the segment's part inside the support: where the ray misses it in this slice the
   * table's interpolation would leave ~1e-10 instead of exactly 0 (and the quad's margin
   * would decide which pixels get it) */
  float chord = sqrt(SUPPORT * SUPPORT - beta2);
  float lo = max(sigma0, -chord), hi = min(sigma1, chord);
  if (hi <= lo) {
    return 0.0;
  }
  float beta = sqrt(beta2);
  return (table_g(hi, beta) - table_g(lo, beta)) / (sigma1 - sigma0);
#else
  float mid = 0.5 * (sigma0 + sigma1);
  return (kernel_at(beta2, sigma0) + 4.0 * kernel_at(beta2, mid) + kernel_at(beta2, sigma1))
         / 6.0;
#endif
}
#endif


void main()
{
  vec2 pixel = gl_FragCoord.xy;
#if RULE == 0
  vec2 a = ray_slope(pixel);   /* the pixel-centre ray */
  float q = length(vec3(a * spread(v_depths.y), v_depths.y) - v_centre) * v_inv_h;
  if (q >= SUPPORT) {
    discard;
  }
  float w = kernel_w(q);
#elif RULE == 1 || RULE == 2
  float w = segment_average(ray_slope(pixel));
#elif MASS_TILES   /* the pixel's mass from the particle's tile (pixel_tiles_frag.glsl) */
  float w = texelFetch(pixel_masses, ivec2(pixel + v_tile), 0).x * v_depth_share;
#else   /* no atlas (too many particles for one): the pixel's mass computed here */
  float w = lateral_mass(pixel, v_centre, v_inv_h)
            * depth_share_per_volume(v_centre, v_inv_h, v_depths);
#endif
  if (w <= 0.0) {
    discard;
  }
  frag_sum = vec4(v_weights * w, 0.0, 0.0);
}
