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
 *             image keeps the mass exactly and shows each pixel's average column. */
float spread(float z)
{
  /* view-space size at depth z of one image-plane unit: z, or 1 when orthographic */
  return mix(1.0, z, perspective);
}

vec2 ray_slope(vec2 pixel)
{
  /* the ray x = a g(z) through a point of the image plane, in pixel units */
  return (pixel / (0.5 * grid_res) - 1.0) * tan_xy + shift_xy;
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

#if RULE == 3
float line_table(int row, float u)
{
  /* row 0 the kernel's mass beyond u >= 0 along one axis (a tail, so that far-out shares
   * keep their digits: 1 - C would cancel), row 1 its whole column at distance u */
  float x = min(u, SUPPORT) / SUPPORT * float(CDF_NODES - 1);
  int i = min(int(x), CDF_NODES - 2);
  return mix(texelFetch(line_tables, ivec2(i, row), 0).x,
             texelFetch(line_tables, ivec2(i + 1, row), 0).x, x - float(i));
}

float share(float lo, float hi)
{
  /* the kernel's mass between lo and hi (units of h) along one axis */
  if (lo >= 0.0) {
    return line_table(0, lo) - line_table(0, hi);
  }
  if (hi <= 0.0) {
    return line_table(0, -hi) - line_table(0, -lo);
  }
  return 1.0 - line_table(0, -lo) - line_table(0, hi);
}

float below(vec2 q)
{
  /* P(q): the projected kernel's mass at x < q.x, y < q.y (bilinear from texel fetches:
   * a sampler's own filtering is 8-bit on many GPUs) */
  vec2 x = (clamp(q, -SUPPORT, SUPPORT) + SUPPORT) / (2.0 * SUPPORT) * float(PIXEL_NODES - 1);
  ivec2 i = min(ivec2(x), ivec2(PIXEL_NODES - 2));
  vec2 f = x - vec2(i);
  float a = texelFetch(pixel_cdf, i, 0).x;
  float b = texelFetch(pixel_cdf, i + ivec2(1, 0), 0).x;
  float c = texelFetch(pixel_cdf, i + ivec2(0, 1), 0).x;
  float d = texelFetch(pixel_cdf, i + ivec2(1, 1), 0).x;
  return mix(mix(a, b, f.x), mix(c, d, f.x), f.y);
}

float edge_gain(float X, vec2 y, float pivot, float slant)
{
  /* the mass between the rectangle's edge x = X and the true, slanted edge
   * x = X + slant (y - pivot), over y in [y.x, y.y] inside the support: Gauss-Legendre
   * along the edge, the strip's width times the column at its middle */
  if (abs(X) >= SUPPORT) {   /* the edge misses the support */
    return 0.0;
  }
  float reach = sqrt(SUPPORT * SUPPORT - X * X);
  vec2 span = clamp(y, -reach, reach);
  float half_len = 0.5 * (span.y - span.x);
  float sum = 0.0;
  for (int g = 0; g < EDGE_NODES; g++) {
    float yg = 0.5 * (span.x + span.y) + half_len * EDGE_X[g];
    float width = slant * (yg - pivot);
    sum += EDGE_W[g] * width * line_table(1, length(vec2(X + 0.5 * width, yg)));
  }
  return sum * half_len;
}

float pixel_mass(vec2 X, vec2 Y, float c)
{
  /* the particle's mass in the pixel's frustum, bounded by the planes at signed distances
   * X.x < X.y (normals n_x near x) and Y.x < Y.y (n_y) from its centre, units of h. Taken
   * as the intersection of two slabs of fixed normals (the planes' own tilts, across the
   * few pixels a particle covers, are second order): the kernel projects along
   * n_x x n_y as the isotropic column C(|q|), and the pixel becomes a parallelogram,
   * its y-edges the lines q2 = Y, its x-edges sigma q1 + c q2 = X (c = n_x . n_y). The
   * rectangle between the x-edges at the row's pivot (its q2 nearest the centre: the same
   * for every pixel of the row, so the cells tile the plane and the masses sum to 1)
   * from four corners of P, plus the slivers between its and the true slanted edges. */
  float sigma = sqrt(1.0 - c * c);
  float pivot = clamp(0.0, Y.x, Y.y);
  vec2 q1 = (X - c * pivot) / sigma;
  float rect = below(vec2(q1.y, Y.y)) - below(vec2(q1.x, Y.y))
             - below(vec2(q1.y, Y.x)) + below(vec2(q1.x, Y.x));
  if (c == 0.0) {   /* on the axes (and orthographic) the pixel stays a rectangle */
    return rect;
  }
  float slant = -c / sigma;
  return rect + edge_gain(q1.y, Y, pivot, slant) - edge_gain(q1.x, Y, pivot, slant);
}

float mass_share(vec2 pixel)
{
  /* the pixel's edge rays (slopes lo, hi: the planes x = lo.x g(z), ...), their signed
   * distances from the particle's centre, and the slice's depth interval */
  vec2 lo = ray_slope(pixel - 0.5);
  vec2 hi = ray_slope(pixel + 0.5);
  float g = spread(v_centre.z);
  vec2 to_lo = (lo * g - v_centre.xy) * inversesqrt(1.0 + perspective * lo * lo);
  vec2 to_hi = (hi * g - v_centre.xy) * inversesqrt(1.0 + perspective * hi * hi);
  vec2 a = perspective * v_centre.xy / g;         /* the particle's ray slope */
  float c = a.x * a.y * inversesqrt((1.0 + a.x * a.x) * (1.0 + a.y * a.y));
  vec2 X = vec2(to_lo.x, to_hi.x) * v_inv_h, Y = vec2(to_lo.y, to_hi.y) * v_inv_h;
  if (X.x >= SUPPORT || X.y <= -SUPPORT || Y.x >= SUPPORT || Y.y <= -SUPPORT) {
    return 0.0;   /* an edge plane has the whole support outside: exactly nothing */
  }
  float pxy = pixel_mass(X, Y, c);
  float pz = share((v_depths.x - v_centre.z) * v_inv_h, (v_depths.z - v_centre.z) * v_inv_h);
  /* over the pixel's cross-section at the particle's depth (across^2 z^2 / L across the
   * ray) times the ray's path in the slice (thickness L): the column the ray caster
   * sums, value x thickness x L, is then the mass in the pixel over its cross-section,
   * the pixel-averaged column of the particle (in units of h, whose h^3 the weights hold) */
  vec2 across = 2.0 * tan_xy / grid_res;
  float z = g * v_inv_h;
  float thickness = v_depths.w * v_inv_h;   /* not back - front: float32 depths cancel */
  float volume = across.x * across.y * z * z * thickness;
  return pxy * pz / volume;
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
#else
  float w = mass_share(pixel);
#endif
  if (w <= 0.0) {
    discard;
  }
  frag_sum = vec4(v_weights * w, 0.0, 0.0);
}
