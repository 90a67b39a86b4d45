/* The kernel's share of this voxel, accumulated additively (blend ONE, ONE) into the slice:
 * R = sum A m/rho <W>, G = sum m/rho <W> (the 1/h^3 of W is folded into the weights).
 * RULE (one shader per rule; the CPU picks each particle's, sph_volume/footprint.py):
 *  0 POINT    W at the voxel centre (point sampling; also the midpoint rule of a depth
 *             average where the slice is much thinner than h);
 *  1 SIMPSON  W averaged along the pixel-centre ray over the slice's depth interval, by
 *             Simpson's rule (short segments: a table difference would cancel in float32);
 *  2 TABLE    that average from the partial-column table G: (G(s1) - G(s0)) / (s1 - s0);
 *             With AREA (shaders of their own) both ray rules average over the pixel's
 *             area too, for particles under AREA_UNTIL_H pixels: N x N Gauss-Legendre
 *             sub-rays (v_area = N + c, c the centre node's extra weight: the blend into
 *             one pixel-centre ray);
 *  3 MASS     the voxel's share of the mass from the kernel's marginal tails along x, y
 *             and depth, for particles narrower than a pixel (point samples would miss
 *             them between pixel centres), scaled so that each pixel's column is the
 *             particle's mass in the pixel over the pixel's cross-section: the image keeps
 *             the mass exactly. */
float spread(float z)
{
  /* view-space size at depth z of one image-plane unit: z, or 1 when orthographic */
  return mix(1.0, z, perspective);
}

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
  float a = texelFetch(column_table, i, 0).x;
  float b = texelFetch(column_table, i + ivec2(1, 0), 0).x;
  float c = texelFetch(column_table, i + ivec2(0, 1), 0).x;
  float d = texelFetch(column_table, i + ivec2(1, 1), 0).x;
  return sign(sigma) * mix(mix(a, b, f.x), mix(c, d, f.x), f.y);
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
  float beta = sqrt(beta2);
  return (table_g(sigma1, beta) - table_g(sigma0, beta)) / (sigma1 - sigma0);
#else
  float mid = 0.5 * (sigma0 + sigma1);
  return (kernel_at(beta2, sigma0) + 4.0 * kernel_at(beta2, mid) + kernel_at(beta2, sigma1))
         / 6.0;
#endif
}
#endif

#if AREA
vec2 ray_slope(vec2 pixel)
{
  /* the ray x = a g(z) through a point of the grid's image plane (pixel units) */
  return (pixel / (0.5 * grid_res) - 1.0) * tan_xy + shift_xy;
}

float area_average(vec2 pixel)
{
  /* the segment average over the pixel's area: N x N Gauss-Legendre sub-rays, the centre
   * one (N is odd) weighted c more and the rest (1 - c) less; N = 1 is the centre ray */
  int n = int(v_area);
  float c = v_area - float(n);
  int base = (n == 3) ? GAUSS_START_3 : (n == 5) ? GAUSS_START_5 : GAUSS_START_7;
  float sum = c * segment_average(ray_slope(pixel));
  for (int i = 0; i < n; i++) {
    for (int j = 0; j < n; j++) {
      vec2 sub = pixel + vec2(GAUSS_X[base + i], GAUSS_X[base + j]);
      sum += (1.0 - c) * GAUSS_W[base + i] * GAUSS_W[base + j] * segment_average(ray_slope(sub));
    }
  }
  return sum;
}
#endif

#if RULE == 3
float tail(float u)
{
  /* the kernel's mass beyond u >= 0 along one axis, tabulated as a tail so that far-out
   * shares keep their digits (1 - C would cancel) */
  float x = min(u, SUPPORT) / SUPPORT * float(CDF_NODES - 1);
  int i = min(int(x), CDF_NODES - 2);
  return mix(texelFetch(tail_table, ivec2(i, 0), 0).x,
             texelFetch(tail_table, ivec2(i + 1, 0), 0).x, x - float(i));
}

float share(float lo, float hi)
{
  /* the kernel's mass between lo and hi (units of h) along one axis */
  if (lo >= 0.0) {
    return tail(lo) - tail(hi);
  }
  if (hi <= 0.0) {
    return tail(-hi) - tail(-lo);
  }
  return 1.0 - tail(-lo) - tail(hi);
}

float mass_share(vec2 pixel)
{
  /* the pixel's x and y extent at the particle's depth, and the slice's depth interval */
  vec2 half_res = 0.5 * grid_res;
  vec2 lo = (((pixel - 0.5) / half_res - 1.0) * tan_xy + shift_xy) * spread(v_centre.z);
  vec2 hi = (((pixel + 0.5) / half_res - 1.0) * tan_xy + shift_xy) * spread(v_centre.z);
  float px = share((lo.x - v_centre.x) * v_inv_h, (hi.x - v_centre.x) * v_inv_h);
  float py = share((lo.y - v_centre.y) * v_inv_h, (hi.y - v_centre.y) * v_inv_h);
  float pz = share((v_depths.x - v_centre.z) * v_inv_h, (v_depths.z - v_centre.z) * v_inv_h);
  /* over the pixel's cross-section at the particle's depth (across^2 z^2 / L across the
   * ray) times the ray's path in the slice (thickness L): the column the ray caster
   * sums, value x thickness x L, is then the mass in the pixel over its cross-section,
   * the pixel-averaged column of the particle (in units of h, whose h^3 the weights hold) */
  vec2 across = 2.0 * tan_xy / grid_res;
  float z = spread(v_centre.z) * v_inv_h;
  float thickness = v_depths.w * v_inv_h;   /* not back - front: float32 depths cancel */
  float volume = across.x * across.y * z * z * thickness;
  return px * py * pz / volume;
}
#endif

void main()
{
  vec2 half_res = 0.5 * grid_res;
  vec2 pixel = gl_FragCoord.xy;
  vec2 a = (pixel / half_res - 1.0) * tan_xy + shift_xy;   /* the pixel-centre ray x = a g(z) */
#if RULE == 0
  float q = length(vec3(a * spread(v_depths.y), v_depths.y) - v_centre) * v_inv_h;
  if (q >= SUPPORT) {
    discard;
  }
  float w = kernel_w(q);
#elif AREA
  float w = area_average(pixel);
#elif RULE == 1 || RULE == 2
  float w = segment_average(a);
#else
  float w = mass_share(pixel);
#endif
  if (w <= 0.0) {
    discard;
  }
  frag_sum = vec4(v_weights * w, 0.0, 0.0);
}
