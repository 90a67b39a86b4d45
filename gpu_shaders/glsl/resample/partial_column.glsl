/* The kernel's partial column in closed form: G(u) = int_0^u w(sqrt(b + s^2)) ds, the
 * integral of w along a line at impact parameter beta = sqrt(b) from its closest point to u
 * (units of h, 0 <= u inside the support); counterpart of Kernel.partial_column (kernels.py).
 * w is a polynomial in q on each piece, and q^2 = b + s^2, so each power integrates exactly:
 *   J0 = u, J2 = b u + u^3 / 3, J4 = b^2 u + 2 b u^3 / 3 + u^5 / 5,
 *   J1 = (u q + b asinh(u / beta)) / 2, J3 = u q^3 / 4 + 3 b J1 / 4, J5 = u q^5 / 6 + 5 b J3 / 6.
 * (A float64 table of G cost twice this arithmetic on llvmpipe: its texel fetches.) The
 * terms partly cancel (10-50x near the support's edge): float32 keeps ~1e-6 of w(0). */
struct LineOdd {   /* J1 and J3 at u */
  float j1, j3;
};

LineOdd line_odd(float b, float inv_beta, float u, float q)
{
  /* asinh(u / beta) = log((u + q) / beta) for u >= 0: no cancellation; b * it -> 0 with b */
  float j1 = 0.5 * (u * q + b * log((u + q) * inv_beta));
  return LineOdd(j1, 0.25 * u * q * q * q + 0.75 * b * j1);
}

#if KERNEL == 0
/* M4: 1 - 3/2 q^2 + 3/4 q^3 inside q = 1, (2 - q)^3 / 4 outside; the line crosses the knot
 * at s = c = sqrt(1 - b) (b < 1); the outer piece's offset is int_0^c (inner - outer)
 * = int_0^c (q - 1)^3. */
float knot_offset(float b, float inv_beta, out float c)
{
  c = sqrt(max(1.0 - b, 0.0));
  if (b >= 1.0) {
    return 0.0;
  }
  LineOdd o = line_odd(b, inv_beta, c, 1.0);
  return -c + 3.0 * o.j1 - 3.0 * (b * c + c * c * c / 3.0) + o.j3;
}

float partial_column_at(float b, float inv_beta, float c, float offset, float u)
{
  float q = sqrt(b + u * u);
  LineOdd o = line_odd(b, inv_beta, u, q);
  float j2 = b * u + u * u * u / 3.0;
  float g = u <= c ? u - 1.5 * j2 + 0.75 * o.j3
                   : 2.0 * u - 3.0 * o.j1 + 1.5 * j2 - 0.25 * o.j3 + offset;
  return 0.3183098861837907 * g;
}
#else
/* Wendland C2: (1 - q/2)^4 (1 + 2q) = 1 - 5/2 q^2 + 5/2 q^3 - 15/16 q^4 + 1/8 q^5, no knot. */
float knot_offset(float b, float inv_beta, out float c)
{
  c = 0.0;
  return 0.0;
}

float partial_column_at(float b, float inv_beta, float c, float offset, float u)
{
  float q = sqrt(b + u * u);
  LineOdd o = line_odd(b, inv_beta, u, q);
  float u2 = u * u;
  float j2 = b * u + u * u2 / 3.0;
  float j4 = b * b * u + 2.0 * b * u * u2 / 3.0 + u * u2 * u2 / 5.0;
  float q2 = q * q;
  float j5 = u * q2 * q2 * q / 6.0 + 5.0 * b * o.j3 / 6.0;
  return 0.4177817256162589 * (u - 2.5 * j2 + 2.5 * o.j3 - 0.9375 * j4 + 0.125 * j5);
}
#endif

/* The first moment's tail: T(q) = int_q^2 w(r) r dr. Along the line r dr = s ds, so
 * int_s0^s1 s w ds = T(q(s0)) - T(q(s1)): the depth moment of the column rule
 * (resample_frag.glsl, DEPTH_MOMENT). Kept as a tail: near the support's edge, where w is
 * small, its digits are the moment's own. */
float moment_tail(float q)
{
#if KERNEL == 0   /* outside q = 1: t^4 / 2 - t^5 / 5 (t = 2 - q) over 4 pi; inside: the
                   * outer piece's 0.3 / (4 pi) plus int_q^1 (1 - 3/2 r^2 + 3/4 r^3) r dr / pi */
  if (q >= 1.0) {
    float t = max(2.0 - q, 0.0);
    float t4 = t * t * t * t;
    return 0.07957747154594767 * t4 * (0.5 - 0.2 * t);
  }
  float q2 = q * q;
  return 0.3183098861837907 * (0.35 - q2 * (0.5 - q2 * (0.375 - 0.15 * q)));
#else   /* 21 / (16 pi) (4 t^5 - 6 t^6 + 16 t^7 / 7), t = 1 - q / 2 */
  float t = max(1.0 - 0.5 * q, 0.0);
  float t5 = t * t * t * t * t;
  return 0.4177817256162589 * t5 * (4.0 - t * (6.0 - 2.2857142857142856 * t));
#endif
}

/* int_lo^hi w along the line (lo < hi inside the support): G is odd in s */
float column_between(float beta2, float lo, float hi)
{
  float inv_beta = 1.0 / max(sqrt(beta2), 1e-30);
  float c;
  float offset = knot_offset(beta2, inv_beta, c);
  return sign(hi) * partial_column_at(beta2, inv_beta, c, offset, abs(hi))
         - sign(lo) * partial_column_at(beta2, inv_beta, c, offset, abs(lo));
}
