/* A particle's mass in a pixel's frustum from the 2D cumulative table P of its projected
 * kernel (footprint.pixel_cdf_table, sampler pixel_cdf); needs view_rays.glsl and
 * mass_lines.glsl. */
float below(vec2 q)
{
  /* P(q): the projected kernel's mass at x < q.x, y < q.y (bilinear from texel fetches:
   * a sampler's own filtering is 8-bit on many GPUs) */
  vec2 x = (clamp(q, -SUPPORT, SUPPORT) + SUPPORT) / (2.0 * SUPPORT) * float(PIXEL_NODES - 1);
  ivec2 i = min(ivec2(x), ivec2(PIXEL_NODES - 2));
  vec2 f = x - vec2(i);
  vec4 n = texelFetch(pixel_cdf, i, 0);   /* its four corners (neighbour-packed) */
  return mix(mix(n.x, n.y, f.x), mix(n.z, n.w, f.x), f.y);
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

float lateral_mass(vec2 pixel, vec3 centre, float inv_h)
{
  /* the particle's mass in the pixel: the pixel's edge rays (slopes lo, hi: the planes
   * x = lo.x g(z), ...) at their signed distances from the particle's centre */
  vec2 lo = ray_slope(pixel - 0.5);
  vec2 hi = ray_slope(pixel + 0.5);
  float g = plane_scale(centre.z);
  vec2 to_lo = (lo * g - centre.xy) * inversesqrt(1.0 + perspective * lo * lo);
  vec2 to_hi = (hi * g - centre.xy) * inversesqrt(1.0 + perspective * hi * hi);
  vec2 a = perspective * centre.xy / g;         /* the particle's ray slope */
  float c = a.x * a.y * inversesqrt((1.0 + a.x * a.x) * (1.0 + a.y * a.y));
  vec2 X = vec2(to_lo.x, to_hi.x) * inv_h, Y = vec2(to_lo.y, to_hi.y) * inv_h;
  if (X.x >= SUPPORT || X.y <= -SUPPORT || Y.x >= SUPPORT || Y.y <= -SUPPORT) {
    return 0.0;   /* an edge plane has the whole support outside: exactly nothing */
  }
  return pixel_mass(X, Y, c);
}

float centre_ray_mass(vec2 pixel, vec3 centre, float inv_h)
{
  /* one ray per pixel's picture as a pixel mass: the kernel's whole column along the
   * pixel-centre ray (C at the ray's impact parameter) times the pixel's cross-section
   * across that ray at the particle's depth, units of h (the share of the mass the
   * pixel-centre column holds) */
  vec2 a = ray_slope(pixel);
  vec2 slope = a * perspective;                 /* dx/dz along the ray */
  float inv_L = inversesqrt(1.0 + dot(slope, slope));
  float g = plane_scale(centre.z);
  vec2 D = (centre.xy - a * g) * inv_h;         /* the particle's offset from the ray */
  float s_c = dot(slope, D) * inv_L;            /* closest approach along the ray */
  float b = sqrt(max(dot(D, D) - s_c * s_c, 0.0));
  vec2 across = 2.0 * tan_xy / grid_res * (g * inv_h);
  return line_table(1, b) * across.x * across.y * inv_L;
}

float band_pixel_mass(vec2 pixel, vec3 centre, float inv_h, vec2 shares)
{
  /* the pixel-mass rule's value of a pixel: its pixel-mass share (shares.x) of the
   * particle's mass in it, and in "average"'s blend band its centre-ray share (shares.y)
   * of the pixel-centre ray's column (footprint.PIXEL_MASS_BAND) */
  float m = shares.x * lateral_mass(pixel, centre, inv_h);
  if (shares.y > 0.0) {   /* (the same branch for every pixel of a particle) */
    m += shares.y * centre_ray_mass(pixel, centre, inv_h);
  }
  return m;
}
