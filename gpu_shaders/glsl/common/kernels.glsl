/* Dimensionless SPH kernels w(q), q = r / h, support 2h; counterparts of sph_volume/kernels.py.
 * The 1/h^3 factor is folded into each particle's weight on the CPU (in float64), so tiny or
 * huge h never overflows float32 here. KERNEL is a define: 0 = M4 cubic spline, 1 = Wendland C2. */
float kernel_w(float q)
{
#if KERNEL == 0   /* (2 - q)^3 / 4 - (1 - q)^3 with both cubes clamped at 0: no branch, whose
                  * both sides SIMD lanes would run (llvmpipe: the ray rules' resampling
                  * 3-6% closer to point sampling's, in-process A/B); float32 within 5.3e-7
                  * of w(0), the branches' 1.5e-7 */
  float t = max(2.0 - q, 0.0), u = max(1.0 - q, 0.0);
  return (0.07957747154594767 * t * t * t - 0.3183098861837907 * u * u * u);
#else
  float t = max(1.0 - 0.5 * q, 0.0);
  float t2 = t * t;
  return 0.4177817256162589 * t2 * t2 * (1.0 + 2.0 * q);
#endif
}
