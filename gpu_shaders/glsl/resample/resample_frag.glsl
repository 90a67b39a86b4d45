/* The kernel's share of this voxel, accumulated additively (blend ONE, ONE) into the slice:
 * R = sum A m/rho <W>, G = sum m/rho <W> (the 1/h^3 of W is folded into the weights).
 * RULE (one shader per rule; the CPU picks each pair's, sph_volume/plan/footprint.py):
 *  POINT      W at the voxel centre (point sampling; also the midpoint rule of a depth
 *             average where the slice is much thinner than h);
 *  GAUSS2, GAUSS3  W averaged along the pixel-centre ray over the slice's depth interval
 *             by 2- or 3-node Gauss-Legendre (short segments: a difference of G would
 *             cancel in float32), its nodes on depth planes the pair's rays share;
 *  COLUMN     that average from the closed-form partial column G (partial_column.glsl):
 *             (G(s1) - G(s0)) / (s1 - s0);
 *  MASS       the particle's mass in the pixel (the kernel's projection along the ray
 *             integrated over the pixel, from the 2D cumulative table P; in the blend
 *             band, blended with the pixel-centre ray's whole column: pixel_mass.glsl)
 *             times each slice's share of its mass along depth (a block of slices
 *             per instance: pixel_mass_vert.glsl, gpu_shaders/resample/mass_blocks_plan.py;
 *             with MASS_PER_PAIR one slice per instance: pixel_mass_quad_vert.glsl), scaled
 *             so that each pixel's column is that mass over the pixel's
 *             cross-section: the image keeps the mass exactly and shows each pixel's
 *             average column. With MASS_TILES the pixel masses were
 *             computed once per particle into an atlas (gpu_shaders/resample/pixel_tiles_plan.py).
 * With DEPTH_MOMENT (Centre Rays frames: gpu_shaders/render.py) B = sum A m/rho <W u>, the
 * field's first moment in depth across the slice (u from -1/2 at its front to 1/2 at its
 * back; sph_volume.transfer.moment_profile has what the ray caster makes of it): the Gauss
 * rules from their nodes, the column rule in closed form (moment_tail), and 0 from the
 * point rule, whose slices are under MIDPOINT_BELOW h deep (its moment under 1e-3 of
 * its mean: it is built without DEPTH_MOMENT). */
vec4 voxel_sum(float w, float moment)
{
  return vec4(v_weights * w, DEPTH_MOMENT != 0 ? v_weights.x * moment : 0.0, 0.0);
}

#if SEGMENT_RULE == RULE_GAUSS2 || SEGMENT_RULE == RULE_GAUSS3
float node_w(vec2 offset, vec2 slope, float dz)
{
  /* w where the ray crosses the depth plane dz (units of h from the centre's depth) */
  return kernel_w(length(vec3(offset + slope * dz, dz)));
}

/* (average of w, average of w u) along the ray x = a g(z) between the slice's depths by
 * Gauss-Legendre (SEGMENT_RULE GAUSS2 or GAUSS3; u the depth across the slice, -1/2 to
 * 1/2: the nodes' own). Arc length along a ray is depth times its length factor, so the
 * nodes along every ray lie on the same depth planes (gauss_nodes.glsl): w at each node is
 * a point sample, as cheap as RULE_POINT's. ``offset``: the ray at the centre's depth;
 * ``slope``: its dx/dz, units of h. */
vec2 gauss_sums(vec2 offset, vec2 slope, vec3 nodes)
{
  float front = node_w(offset, slope, nodes.x);
  float back = node_w(offset, slope, nodes.z);
#if SEGMENT_RULE == RULE_GAUSS3   /* weights 5/18, 8/18, 5/18 at u = -/+ sqrt(3/5) / 2, 0 */
  return vec2(0.2777777777777778 * (front + back)
              + 0.4444444444444444 * node_w(offset, slope, nodes.y),
              0.10758287072798381 * (back - front));
#else   /* GAUSS2: weights 1/2 at u = -/+ 1 / (2 sqrt 3) (nodes.y is nodes.z) */
  return vec2(0.5 * (front + back), 0.14433756729740643 * (back - front));
#endif
}
#endif

#if RAY_BLOCKS
/* (a block of slices at once: the main below) */
vec2 sprite_pixel_ray()
{
  /* the slope of this fragment's pixel-centre ray; a pixel of another sprite part's is
   * discarded (a box wider than the widest point is several sprites) */
  vec2 pixel = gl_FragCoord.xy;
  if (any(lessThan(pixel, v_box.xy)) || any(greaterThan(pixel, v_box.zw))) {
    discard;
  }
  return ray_slope(pixel);
}
#elif SEGMENT_RULE == RULE_COLUMN
/* (average of w, average of w u) along the ray x = a g(z) between the slice's depths, in
 * units of h, from the closed-form partial column (segments over GAUSS3_BELOW h long: no
 * cancellation) and the moment's tail */
vec2 segment_sums(vec2 a)
{
  /* (from the pair's v_ray_centre and v_faces: what does not depend on the pixel is done
   * once per pair, in the vertex shader) */
  vec2 slope = a * perspective;                 /* dx/dz along the ray */
  float L2 = 1.0 + dot(slope, slope);
  float inv_L = inversesqrt(L2);                /* (one op where sqrt and a division were) */
  vec2 D = v_ray_centre.xy - a * v_ray_centre.z;  /* particle's offset from the ray */
  float s_c = dot(slope, D) * inv_L;            /* closest approach along the ray */
  float beta2 = max(dot(D, D) - s_c * s_c, 0.0);
  if (beta2 >= SUPPORT * SUPPORT) {
    return vec2(0.0);
  }
  vec2 sigma = v_faces * (L2 * inv_L) - s_c;    /* the slice's faces along the ray */
  /* only the segment's part inside the support: exactly 0 where the ray misses it in this
   * slice (whatever the quad's margin) */
  float chord = sqrt(SUPPORT * SUPPORT - beta2);
  float lo = max(sigma.x, -chord), hi = min(sigma.y, chord);
  if (hi <= lo) {
    return vec2(0.0);
  }
  float column = column_between(beta2, lo, hi);
  float span = sigma.y - sigma.x;
  float moment = 0.0;
#if DEPTH_MOMENT   /* int (s - s_mid) w ds = T(q(lo)) - T(q(hi)) - s_mid int w ds */
  moment = (moment_tail(sqrt(beta2 + lo * lo)) - moment_tail(sqrt(beta2 + hi * hi))
            - 0.5 * (sigma.x + sigma.y) * column) / (span * span);
#endif
  return vec2(column / span, moment);
}
#elif SEGMENT_RULE
/* (the nodes' depth planes from the pair's faces here, not in the vertex stage: the ray
 * blocks take them in their fragments, and a node an ulp off between the two stages moved
 * w by 2e-6 of itself near the support's edge, where its relative slope is steep) */
vec2 segment_sums(vec2 a)
{
  return gauss_sums(a * v_ray_centre.z - v_ray_centre.xy, a * perspective,
                    gauss_nodes(v_faces));
}
#endif


#if RAY_BLOCKS && SEGMENT_RULE == RULE_COLUMN
/* The column rule a block of slices at a time (ray_block_vert.glsl): the ray's partial
 * column G at each face of the block once, each drawn slice's average (G(s1) - G(s0)) /
 * (s1 - s0) from its two faces, the same arithmetic as segment_average per pair. */
float signed_column(int face, int used, float beta2, float inv_beta, float c, float offset,
                    float s)
{
  /* int_0^s w along the ray (G is odd in s), where a drawn slice has this face */
  return ((used >> face) & 1) != 0
      ? sign(s) * partial_column_at(beta2, inv_beta, c, offset, abs(s)) : 0.0;
}

float face_tail(int face, int used, float beta2, float s)
{
  /* the moment's tail T at a face (0 where no drawn slice has it, or no DEPTH_MOMENT) */
  return DEPTH_MOMENT != 0 && ((used >> face) & 1) != 0 ? moment_tail(sqrt(beta2 + s * s))
                                                        : 0.0;
}

vec4 slice_sum(int slice, float g0, float g1, float s0, float s1, float t0, float t1)
{
  if (((v_drawn >> slice) & 1) == 0) {
    return vec4(0.0);
  }
  float span = s1 - s0;
  float w = (g1 - g0) / span;
  /* (float32 cancellation near the support's edge can leave a difference a rounding
   * below 0: dropped, as a pair's fragment with w <= 0 is) */
  if (w <= 0.0) {
    return vec4(0.0);
  }
  return voxel_sum(w, (t0 - t1 - 0.5 * (s0 + s1) * (g1 - g0)) / (span * span));
}

void main()
{
  vec2 a = sprite_pixel_ray();
  vec2 slope = a * perspective;
  float L2 = 1.0 + dot(slope, slope);
  float inv_L = inversesqrt(L2);
  vec2 D = v_ray_centre.xy - a * v_ray_centre.z;
  float s_c = dot(slope, D) * inv_L;
  float beta2 = max(dot(D, D) - s_c * s_c, 0.0);
  if (beta2 >= SUPPORT * SUPPORT) {
    discard;   /* the ray misses the support at every depth */
  }
  float chord = sqrt(SUPPORT * SUPPORT - beta2);
  vec4 s03 = v_faces_0_3 * (L2 * inv_L) - s_c;   /* the faces along the ray */
  vec3 s46 = v_faces_4_6 * (L2 * inv_L) - s_c;
  vec4 c03 = clamp(s03, -chord, chord);          /* their parts inside the support */
  vec3 c46 = clamp(s46, -chord, chord);
  float inv_beta = 1.0 / max(sqrt(beta2), 1e-30);
  float c;
  float offset = knot_offset(beta2, inv_beta, c);
  int used = v_drawn | (v_drawn << 1);   /* the faces of the slices drawn */
  vec4 g03 = vec4(signed_column(0, used, beta2, inv_beta, c, offset, c03.x),
                  signed_column(1, used, beta2, inv_beta, c, offset, c03.y),
                  signed_column(2, used, beta2, inv_beta, c, offset, c03.z),
                  signed_column(3, used, beta2, inv_beta, c, offset, c03.w));
  vec3 g46 = vec3(signed_column(4, used, beta2, inv_beta, c, offset, c46.x),
                  signed_column(5, used, beta2, inv_beta, c, offset, c46.y),
                  signed_column(6, used, beta2, inv_beta, c, offset, c46.z));
  vec4 t03 = vec4(face_tail(0, used, beta2, c03.x), face_tail(1, used, beta2, c03.y),
                  face_tail(2, used, beta2, c03.z), face_tail(3, used, beta2, c03.w));
  vec3 t46 = vec3(face_tail(4, used, beta2, c46.x), face_tail(5, used, beta2, c46.y),
                  face_tail(6, used, beta2, c46.z));
  block_sum0 = slice_sum(0, g03.x, g03.y, s03.x, s03.y, t03.x, t03.y);
  block_sum1 = slice_sum(1, g03.y, g03.z, s03.y, s03.z, t03.y, t03.z);
  block_sum2 = slice_sum(2, g03.z, g03.w, s03.z, s03.w, t03.z, t03.w);
  block_sum3 = slice_sum(3, g03.w, g46.x, s03.w, s46.x, t03.w, t46.x);
  block_sum4 = slice_sum(4, g46.x, g46.y, s46.x, s46.y, t46.x, t46.y);
  block_sum5 = slice_sum(5, g46.y, g46.z, s46.y, s46.z, t46.y, t46.z);
}
#elif RAY_BLOCKS
/* A Gauss rule a block of slices at a time (ray_block_vert.glsl): each drawn slice's
 * nodes from its two faces (gauss_nodes.glsl, as the per-pair vertex shader takes them) and
 * the same weighted sum as segment_average per pair. */
vec4 gauss_sum(int slice, vec2 offset, vec2 slope, vec2 faces)
{
  if (((v_drawn >> slice) & 1) == 0) {
    return vec4(0.0);
  }
  vec2 sums = gauss_sums(offset, slope, gauss_nodes(faces));
  return sums.x > 0.0 ? voxel_sum(sums.x, sums.y) : vec4(0.0);   /* (a pair's fragment drops
                                                                  * w <= 0) */
}

void main()
{
  vec2 a = sprite_pixel_ray();
  vec2 slope = a * perspective;
  vec2 offset = a * v_ray_centre.z - v_ray_centre.xy;
  block_sum0 = gauss_sum(0, offset, slope, v_faces_0_3.xy);
  block_sum1 = gauss_sum(1, offset, slope, v_faces_0_3.yz);
  block_sum2 = gauss_sum(2, offset, slope, v_faces_0_3.zw);
  block_sum3 = gauss_sum(3, offset, slope, vec2(v_faces_0_3.w, v_faces_4_6.x));
  block_sum4 = gauss_sum(4, offset, slope, v_faces_4_6.xy);
  block_sum5 = gauss_sum(5, offset, slope, v_faces_4_6.yz);
}
#else
void main()
{
  vec2 pixel = gl_FragCoord.xy;
#if RULE == RULE_POINT
  vec2 a = ray_slope(pixel);   /* the pixel-centre ray */
  float q = length(vec3(a * plane_scale(v_depths.y), v_depths.y) - v_centre) * v_inv_h;
  if (q >= SUPPORT) {
    discard;
  }
  float w = kernel_w(q);
  float moment = 0.0;
#elif RULE == RULE_GAUSS2 || RULE == RULE_GAUSS3 || RULE == RULE_COLUMN
  vec2 sums = segment_sums(ray_slope(pixel));
  float w = sums.x;
  float moment = sums.y;
#else   /* RULE_MASS: the pixel's mass (and in the blend band the centre ray's column) */
  if (any(lessThan(pixel, v_box.xy)) || any(greaterThan(pixel, v_box.zw))) {
    discard;
  }
#if MASS_TILES   /* from the particle's tile (pixel_tiles_frag.glsl) */
  float w = texelFetch(pixel_masses, ivec2(pixel + v_tile), 0).x;
#else   /* no atlas (too many particles for one): computed here */
  float w = band_pixel_mass(pixel, v_centre, v_inv_h, v_shares);
#endif
#endif
  if (w <= 0.0) {
    discard;
  }
#if RULE == RULE_MASS && MASS_PER_PAIR   /* into the pair's slice, its share in depth */
  frag_sum = vec4(v_weights * w * v_slice_share, 0.0, 0.0);
#elif RULE == RULE_MASS   /* into each slice of the block its share in depth */
  vec2 value = v_weights * w;
  block_sum0 = vec4(value * v_slice_shares.x, 0.0, 0.0);
  block_sum1 = vec4(value * v_slice_shares.y, 0.0, 0.0);
  block_sum2 = vec4(value * v_slice_shares.z, 0.0, 0.0);
  block_sum3 = vec4(value * v_slice_shares.w, 0.0, 0.0);
  block_sum4 = vec4(value * v_slice_shares_45.x, 0.0, 0.0);
  block_sum5 = vec4(value * v_slice_shares_45.y, 0.0, 0.0);
#else
  frag_sum = voxel_sum(w, moment);
#endif
}
#endif
