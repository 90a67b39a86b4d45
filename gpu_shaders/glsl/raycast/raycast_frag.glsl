/* Direct volume rendering along one pixel's column of the perspective grid, one depth slab
 * at a time: colour, transmittance and depth so far come in from the previous slab
 * (prev_colour, prev_aux), slices [slice_begin, slice_end) are added, the sum goes out.
 * Front to back over the slices; each slice is the ray segment between its edges, sampled
 * at its centre plane (bilinear in x and y from texel fetches, exact at voxel centres),
 * mapped through the transfer function and composited in optical depth: the table's
 * opacity A per unit_length becomes the increment dtau = -ln(1 - A) ds / unit_length
 * (with series where A or dtau is tiny, so nothing is lost to 1 - A rounding), tau is
 * summed with a compensation term, and T = exp(-tau); the ray stops once T is below
 * TERMINATE_TRANSMITTANCE. Slice depths come from a texture computed in float64 (texel
 * k + 1: front, centre, back, thickness). Twin of sph_volume.reference.raycast_grid.
 *
 * DVR (0/1) and ISO_COUNT (0..4) select direct volume rendering, iso-surfaces or both
 * (hybrid: each surface is composited where the ray crosses it, in depth order with the
 * volume). A crossing is found between consecutive samples and refined linearly; its
 * normal is the view-space gradient: central differences across the grid in x and y, and
 * along the column in depth over the true distance between the log-spaced slices, turned
 * into d/dz at fixed x, y by the chain rule (the column is a ray: x = a_x z).
 *
 * N_LAYERS datasets share the slices (layer d of slice k sits at texture layer
 * d * layer_stride + k - layer_base); each has its own transfer function (row d of lut) and
 * value mapping (layer_params texels 2d, 2d + 1). Within a slice their media mix:
 * dtau = sum dtau_d, colour += T (1 - e^-dtau) sum(dtau_d rgb_d) / dtau. STOP_DEPTH cuts
 * each ray at the view depth in stop_depth (the slice holding it becomes a partial
 * segment). COLUMN sums each dataset's field times true segment length (compensated, two
 * datasets per column target, through to the end: no early termination for them). */
vec4 layer_param(int d, int which)
{
  return texelFetch(layer_params, ivec2(2 * d + which, 0), 0);
}

vec4 lut_lookup(float t, int d, int size)
{
  float x = clamp(t, 0.0, 1.0) * float(size - 1);
  int i0 = min(int(floor(x)), size - 2);
  float f = x - float(i0);
  return mix(texelFetch(lut, ivec2(i0, d), 0), texelFetch(lut, ivec2(i0 + 1, d), 0), f);
}

float scale_value(float v, vec4 p, bool log_scale)
{
  /* p = (value_scale, value_offset, 1 / unit_length, weight_scale) */
  if (log_scale) {
    return v > 0.0 ? log2(v) * p.x + p.y : 0.0;
  }
  return v * p.x + p.y;
}

float field_value(vec2 sums, float weight_scale)
{
  /* Shepard (weight_scale > 0): the field divided by the kernel-weight sum (grid units:
   * field / field_scale); weight_scale 0: the plain sum */
  if (weight_scale > 0.0) {
    return sums.y > 0.0 ? sums.x / (sums.y * weight_scale) : 0.0;
  }
  return sums.x;
}

vec4 slice_depth(int k)
{
  int i = k + 1;   /* row 0 is the ghost slice in front of slice 0 */
  return texelFetch(slice_depths, ivec2(i % TEX_WIDTH, i / TEX_WIDTH), 0);
}

float optical_depth(float opacity, float ratio)
{
  /* -ln(1 - A) * ratio, accurate for tiny A (where 1 - A rounds) and capped for A = 1 */
  float a = clamp(opacity, 0.0, 1.0);
  float per_unit = a < 1e-2 ? a * (1.0 + a * (0.5 + a * (1.0 / 3.0 + 0.25 * a)))
                            : -log(max(1.0 - a, 1e-30));
  return per_unit * ratio;
}

float one_minus_exp(float x)
{
  /* 1 - exp(-x) without cancellation for small x */
  return x < 1e-3 ? x * (1.0 - x * (0.5 - x / 6.0)) : 1.0 - exp(-x);
}

void add_optical_depth(inout vec2 tau, float dtau)
{
  /* compensated (Kahan) sum: thousands of tiny increments keep their digits */
  float y = dtau - tau.y;
  float t = tau.x + y;
  tau.y = (t - tau.x) - y;
  tau.x = t;
}

#if PREINTEGRATE
vec4 tf_entry(int i, int d)
{
  return texelFetch(tf_integrals, ivec2(i, 2 * d), 0);
}

vec4 tf_running(int i, int d)
{
  return texelFetch(tf_integrals, ivec2(i, 2 * d + 1), 0);
}

vec4 segment_mean(float ta, float tb, int d, int size)
{
  /* mean (kappa rgb, kappa) over t running linearly from ta to tb (ta != tb): in units of
   * table entries (x = t (size - 1)); the table is clamped, so beyond its ends the end
   * entries hold. Every piece is weighted by its own length and the sum divided by the
   * sum of those lengths (not by tb - ta): the float32 rounding of where the pieces meet
   * then moves the mean by an ulp, however short the segment */
  float n = float(size - 1);
  float lo = min(ta, tb) * n;
  float hi = max(ta, tb) * n;
  float below = max(min(hi, 0.0) - lo, 0.0);
  float above = max(hi - max(lo, n), 0.0);
  vec4 sum = tf_entry(0, d) * below + tf_entry(size - 1, d) * above;
  float total = below + above;
  float a = clamp(lo, 0.0, n);
  float b = clamp(hi, 0.0, n);
  int ia = min(int(floor(a)), size - 2);
  float ua = a - float(ia);
  vec4 fa0 = tf_entry(ia, d);
  vec4 fa1 = tf_entry(ia + 1, d);
  if (b > a) {
    int ib = min(int(floor(b)), size - 2);
    float ub = b - float(ib);
    if (ia == ib) {   /* within one entry's interval: in closed form */
      sum += (ub - ua) * (fa0 + (fa1 - fa0) * (0.5 * (ua + ub)));
      total += ub - ua;
    }
    else {   /* the partial intervals at the ends, the running integral between */
      vec4 fb0 = tf_entry(ib, d);
      vec4 fb1 = tf_entry(ib + 1, d);
      sum += (1.0 - ua) * (fa0 + (fa1 - fa0) * (0.5 * (ua + 1.0))) +
             ub * (fb0 + (fb1 - fb0) * (0.5 * ub)) +
             (tf_running(ib, d) - tf_running(ia + 1, d)) * n;
      total += (1.0 - ua) + float(ib - ia - 1) + ub;
    }
  }
  return total > 0.0 ? sum / total : mix(fa0, fa1, ua);
}

float ln_or_zero(float v)
{
  return v > 0.0 ? log(v) : 0.0;
}

void exponential_edges(float ln_here, float g, vec4 p, out float ta, out float tb)
{
  /* t at the front and back edges of the exponential whose mean is e^ln_here and whose
   * ln(back / front) is g (capped at MAX_LOG_RISE) */
  float half_g = 0.5 * clamp(g, -MAX_LOG_RISE, MAX_LOG_RISE);
  float x = abs(half_g);   /* the mean of e^(2 half_g u), u in [-1/2, 1/2], is sinh(x) / x */
  float ln_level;          /* ln(x / sinh x): its series below 0.1 (the next term 4e-10) */
  if (x < 0.1) {
    float x2 = x * x;
    ln_level = x2 * (-1.0 / 6.0 + x2 * (1.0 / 180.0 - x2 / 2835.0));
  }
  else {
    float e = exp(x);
    ln_level = log(2.0 * x / (e - 1.0 / e));
  }
  float per_ln = p.x * 1.4426950408889634;   /* t per unit of ln v (scale_value: log2) */
  float t_centre = (ln_here + ln_level) * per_ln + p.y;
  ta = t_centre - half_g * per_ln;
  tb = t_centre + half_g * per_ln;
}

void exponential_t(float before, float here, float after, vec3 ln_v, vec4 p, out float ta,
                   out float tb)
{
  /* the table positions t at the slice's front and back edges under log scaling, from the
   * field at the centres of the slice before, this one and the next and their logs
   * ``ln_v`` (0 where a value is <= 0): the field exponential in depth with the mean
   * ``here``, the neighbours' log slope (one-sided where one is 0) capped at MAX_LOG_RISE,
   * so t runs linearly across the slice. Twin of sph_volume.transfer.slice_profile, which
   * says why. The logs come in from the ray's loop: one per slice, not three. */
  if (here <= 0.0) {
    ta = 0.0;   /* (scale_value's t of v <= 0 under log scaling) */
    tb = 0.0;
    return;
  }
  float g = 0.0;   /* ln(back / front) */
  if (before > 0.0 && after > 0.0) {
    g = 0.5 * (ln_v.z - ln_v.x);
  }
  else if (before > 0.0) {
    g = ln_v.y - ln_v.x;
  }
  else if (after > 0.0) {
    g = ln_v.z - ln_v.y;
  }
  exponential_edges(ln_v.y, g, p, ta, tb);
}

#if DEPTH_MOMENTS
void moment_t(float here, float moment, vec4 p, bool log_scale, out float ta, out float tb)
{
  /* the table positions t at the slice's edges from its own mean and depth moment (the
   * grid's B: the average of v u, u from -1/2 to 1/2 across the slice). Linear: v = here
   * + 12 moment u, limited so that neither edge goes negative; log: the exponential with
   * that mean and moment, ln(back / front) from Cohen's Pade approximant of the inverse
   * Langevin function and one Newton step. Twin of sph_volume.transfer.moment_profile,
   * which says why. */
  if (!log_scale) {
    float half_rise = clamp(6.0 * moment, -abs(here), abs(here));
    ta = scale_value(here - half_rise, p, false);
    tb = scale_value(here + half_rise, p, false);
    return;
  }
  if (here <= 0.0) {
    ta = 0.0;   /* (scale_value's t of v <= 0 under log scaling) */
    tb = 0.0;
    return;
  }
  float y = clamp(2.0 * moment / here, -MAX_MOMENT_RATIO, MAX_MOMENT_RATIO);
  float g = clamp(2.0 * y * (3.0 - y * y) / (1.0 - y * y), -MAX_LOG_RISE, MAX_LOG_RISE);
  float g2 = g * g;
  float ratio, slope;   /* coth(g / 2) / 2 - 1 / g and its derivative (series below 0.5) */
  if (abs(g) < 0.5) {
    ratio = g * (1.0 / 12.0 - g2 * (1.0 / 720.0 - g2 / 30240.0));
    slope = 1.0 / 12.0 - g2 * (1.0 / 240.0 - g2 / 6048.0);
  }
  else {
    float s = sinh(0.5 * g);
    ratio = 0.5 / tanh(0.5 * g) - 1.0 / g;
    slope = 1.0 / g2 - 0.25 / (s * s);
  }
  exponential_edges(log(here), g - (ratio - 0.5 * y) / slope, p, ta, tb);
}
#endif

void segment_medium(float ta[N_LAYERS], float tb[N_LAYERS], float ds, vec4 params[N_LAYERS],
                    vec4 flags[N_LAYERS], out float dtau, out vec3 emitted)
{
  /* a ray segment of length ds along which each dataset's table position runs linearly
   * from ta to tb as one mean medium: its optical depth and sum dtau_d rgb_d (mean
   * extinction and extinction-weighted colour, mixed as the media are) */
  dtau = 0.0;
  emitted = vec3(0.0);
  for (int d = 0; d < N_LAYERS; d++) {
    if (flags[d].z > 0.5 && ta[d] <= 0.0 && tb[d] <= 0.0) {
      continue; /* below the range and the table starts transparent: nothing to add */
    }
    float length = ds * params[d].z;   /* in units of the opacity length */
    if (ta[d] == tb[d]) {   /* a flat segment: the table's own rule, as without pre-integration */
      vec4 rgba = lut_lookup(ta[d], d, int(flags[d].x));
      float dtau_d = optical_depth(rgba.a, length);
      dtau += dtau_d;
      emitted += dtau_d * rgba.rgb;
      continue;
    }
    vec4 mean = segment_mean(ta[d], tb[d], d, textureSize(tf_integrals, 0).x);
    dtau += mean.a * length;
    emitted += mean.rgb * length;
  }
}

void add_medium(float dtau, vec3 emitted, inout vec3 colour, inout vec2 tau, inout float trans)
{
  if (dtau > 0.0) {
    colour += trans * one_minus_exp(dtau) * (emitted / dtau);
    add_optical_depth(tau, dtau);
    trans = exp(-tau.x);
  }
}

void add_linear_segment(float ta[N_LAYERS], float tb[N_LAYERS], float ds, vec4 params[N_LAYERS],
                        vec4 flags[N_LAYERS], inout vec3 colour, inout vec2 tau,
                        inout float trans)
{
  /* one ray segment along which each dataset's t runs linearly from ta to tb. A mean
   * medium forgets the order of what is inside it: where the segment is optically thick
   * the light of its back is seen through its front. There it is cut into pieces of
   * optical depth up to about MAX_PIECE_TAU (at most MAX_PIECES), each its own mean
   * medium, front to back (flat segments are one medium: whole). Twin of
   * sph_volume.reference.FrontToBack.add_linear. */
  float dtau;
  vec3 emitted;
  segment_medium(ta, tb, ds, params, flags, dtau, emitted);
  bool sloped = false;
  for (int d = 0; d < N_LAYERS; d++) {
    sloped = sloped || ta[d] != tb[d];
  }
  int pieces = sloped && dtau > MAX_PIECE_TAU ? min(int(ceil(dtau / MAX_PIECE_TAU)), MAX_PIECES)
                                              : 1;
  if (pieces == 1) {
    add_medium(dtau, emitted, colour, tau, trans);
    return;
  }
  float step = 1.0 / float(pieces);
  for (int j = 0; j < pieces; j++) {
    float a[N_LAYERS];
    float b[N_LAYERS];
    for (int d = 0; d < N_LAYERS; d++) {
      a[d] = mix(ta[d], tb[d], float(j) * step);
      b[d] = j == pieces - 1 ? tb[d] : mix(ta[d], tb[d], float(j + 1) * step);
    }
    segment_medium(a, b, ds * step, params, flags, dtau, emitted);
    add_medium(dtau, emitted, colour, tau, trans);
  }
}
#endif

vec3 fetch_sums(ivec2 i0, ivec2 i1, vec2 f, int slice, int d)
{
  /* the grid's channels at the pixel's column (bilinear; the depth moment in z where the
   * grid has it) */
#if N_LAYERS > 1
  int k = d * layer_stride + slice - layer_base;
#else
  int k = slice - layer_base;
#endif
#if SAME_RES
  /* image pixel = grid column: the voxel itself (what bilinear gives at its centre) */
  return texelFetch(grid, ivec3(ivec2(gl_FragCoord.xy), k), 0).xyz;
#endif
  vec3 a = texelFetch(grid, ivec3(i0.x, i0.y, k), 0).xyz;
  vec3 b = texelFetch(grid, ivec3(i1.x, i0.y, k), 0).xyz;
  vec3 c = texelFetch(grid, ivec3(i0.x, i1.y, k), 0).xyz;
  vec3 d4 = texelFetch(grid, ivec3(i1.x, i1.y, k), 0).xyz;
  return mix(a * (1.0 - f.x) + b * f.x, c * (1.0 - f.x) + d4 * f.x, f.y);
}

float fetch_column(ivec2 i0, ivec2 i1, vec2 f, int slice, int d, float weight_scale)
{
  return field_value(fetch_sums(i0, i1, f, slice, d).xy, weight_scale);
}

#if ISO_COUNT > 0
/* (iso-surfaces: one dataset, layer 0) */
float value_at(vec2 s, int slice)
{
  /* bilinear (clamped) at grid coordinates s of a resident slice (ghosts included) */
  ivec3 res = textureSize(grid, 0);
  int k = clamp(slice - layer_base, 0, res.z - 1);
  vec2 x = clamp(s - 0.5, vec2(0.0), vec2(res.xy - 1));
  ivec2 i0 = min(ivec2(floor(x)), max(res.xy - 2, ivec2(0)));
  ivec2 i1 = min(i0 + 1, res.xy - 1);
  vec2 f = x - vec2(i0);
  vec2 a = texelFetch(grid, ivec3(i0.x, i0.y, k), 0).xy;
  vec2 b = texelFetch(grid, ivec3(i1.x, i0.y, k), 0).xy;
  vec2 c = texelFetch(grid, ivec3(i0.x, i1.y, k), 0).xy;
  vec2 d = texelFetch(grid, ivec3(i1.x, i1.y, k), 0).xy;
  return field_value(mix(a * (1.0 - f.x) + b * f.x, c * (1.0 - f.x) + d * f.x, f.y),
                     layer_param(0, 0).w);   /* (gradients only: not in the hot loop) */
}

vec3 view_gradient(vec2 s, int k, vec2 slope)
{
  vec2 res = vec2(textureSize(grid, 0).xy);
  float z = slice_depth(k).y;
  vec2 width = 2.0 * mix(1.0, z, perspective) * tan_xy / res;  /* voxel size across, at z */
  float gx = (value_at(s + vec2(1.0, 0.0), k) - value_at(s - vec2(1.0, 0.0), k)) / (2.0 * width.x);
  float gy = (value_at(s + vec2(0.0, 1.0), k) - value_at(s - vec2(0.0, 1.0), k)) / (2.0 * width.y);
  float z_prev = slice_depth(k - 1).y;
  float z_next = slice_depth(k + 1).y;
  float along = (value_at(s, k + 1) - value_at(s, k - 1)) / (z_next - z_prev);
  return vec3(gx, gy, along - (gx * slope.x + gy * slope.y) * perspective);  /* ortho: x fixed */
}
#endif

void main()
{
  ivec3 res = textureSize(grid, 0);
  vec2 s = gl_FragCoord.xy * (vec2(res.xy) / image_res);       /* grid coordinates */
  vec2 x = clamp(s - 0.5, vec2(0.0), vec2(res.xy - 1));
  ivec2 i0 = min(ivec2(floor(x)), max(res.xy - 2, ivec2(0)));
  ivec2 i1 = min(i0 + 1, res.xy - 1);
  vec2 f = x - vec2(i0);

  /* the ray x = a g(z), g = z (pinhole) or 1 (orthographic: parallel rays) */
  vec2 a = (s / (0.5 * vec2(res.xy)) - 1.0) * tan_xy + shift_xy;
  float length_factor = sqrt(1.0 + perspective * dot(a, a));
  ivec2 pixel = ivec2(gl_FragCoord.xy);
  vec3 colour = texelFetch(prev_colour, pixel, 0).rgb;
  vec4 aux = texelFetch(prev_aux, pixel, 0);
  float depth = aux.x;
  float trans = aux.y;
  vec2 tau = aux.zw;   /* optical depth so far and its compensation term */
  /* per dataset, once per pixel: (value scale, offset, 1 / unit_length, weight scale) and
   * (table length, log scaling, table starts transparent, 0) */
  vec4 params[N_LAYERS];
  vec4 flags[N_LAYERS];
  for (int d = 0; d < N_LAYERS; d++) {
    params[d] = layer_param(d, 0);
    flags[d] = layer_param(d, 1);
  }
#if COLUMN
  vec4 columns[2] = vec4[2](texelFetch(prev_column0, pixel, 0), texelFetch(prev_column1, pixel, 0));
  bool live = trans >= TERMINATE_TRANSMITTANCE;   /* colour still adds; columns always do */
  int begin = slice_begin;
#else
  bool live = true;
  int begin = trans < TERMINATE_TRANSMITTANCE ? slice_end : slice_begin;
#endif
#if RANGES
  /* only the slices this pixel's screen tile has particles in (plus, for iso, the slice
   * after them where a surface is left): elsewhere the values are 0 and add nothing */
  vec2 range = texelFetch(slice_ranges, pixel / RANGE_TILE, 0).xy;
  begin = max(begin, int(range.x));
  int end = min(slice_end, int(range.y));
#else
  int end = slice_end;
#endif
#if STOP_DEPTH
  float stop = texelFetch(stop_depth, pixel, 0).x;   /* view depth of the scene's surface */
#endif
#if ISO_COUNT > 0
  vec3 ray_dir = normalize(vec3(a * perspective, 1.0));
  float previous = fetch_column(i0, i1, f, max(begin - 1, 0), 0, params[0].w);
#endif
#if DVR && PREINTEGRATE && !DEPTH_MOMENTS
  /* the field at the centres of the slice before, this one and the next (ghosts) */
  float v_before[N_LAYERS];
  float v_here[N_LAYERS];
  vec2 ln_v[N_LAYERS];   /* their logs under log scaling (ln_or_zero) */
  for (int d = 0; d < N_LAYERS; d++) {
    v_before[d] = fetch_column(i0, i1, f, begin - 1, d, params[d].w);
    v_here[d] = fetch_column(i0, i1, f, begin, d, params[d].w);
    ln_v[d] = flags[d].y > 0.5 ? vec2(ln_or_zero(v_before[d]), ln_or_zero(v_here[d]))
                               : vec2(0.0);
  }
#endif
  for (int k = begin; k < end; k++) {
    vec4 slice = slice_depth(k);
    /* the depth a pixel gets where its transmittance first falls below DEPTH_TRANSMITTANCE
     * in this slice: the slice's centre, or the scene's surface in front of it */
#if STOP_DEPTH
    float depth_here = min(slice.y, stop);
#else
    float depth_here = slice.y;
#endif
#if STOP_DEPTH
    if (slice.x >= stop) {
      break;   /* the rest of the ray is behind the surface */
    }
    /* the slice holding the surface is cut there (thickness kept in float64 otherwise) */
    float ds = (slice.z <= stop ? slice.w : stop - slice.x) * length_factor;
#else
    float ds = slice.w * length_factor;
#endif
#if ISO_COUNT > 0
    float v = fetch_column(i0, i1, f, k, 0, params[0].w);
    if (live && k > 0 && v != previous) {
      bool rising = v > previous;
      for (int m = 0; m < ISO_COUNT; m++) {
        int n = rising ? m : ISO_COUNT - 1 - m;   /* crossings in the order the ray meets them */
        float iso = texelFetch(iso_table, 2 * n, 0).x;
        if ((previous - iso) * (v - iso) > 0.0 || (previous == iso)) {
          continue;
        }
        float frac = (iso - previous) / (v - previous);
#if STOP_DEPTH
        float z0 = slice_depth(k - 1).y;
        if (z0 * exp(frac * log(slice_depth(k).y / z0)) >= stop) {
          continue;   /* a crossing behind the surface */
        }
#endif
        int k_near = frac < 0.5 ? k - 1 : k;
        vec3 gradient = -view_gradient(s, k_near, a);
        /* scaled first: a tiny gradient's squared length underflows float32 (a NaN normal
         * once); none at all (the samples alike on every side, as at a silhouette) gets
         * no direction: ambient light only */
        float largest = max(max(abs(gradient.x), abs(gradient.y)), abs(gradient.z));
        vec3 normal = largest > 0.0 ? normalize(gradient / largest) : vec3(0.0);
        vec4 surface = texelFetch(iso_table, 2 * n + 1, 0);
        float light = AMBIENT + (1.0 - AMBIENT) * abs(dot(normal, ray_dir));
        colour += trans * surface.a * surface.rgb * light;
        add_optical_depth(tau, optical_depth(surface.a, 1.0));
        trans = exp(-tau.x);
        if (depth == BACKGROUND_DEPTH && trans < DEPTH_TRANSMITTANCE) {
          /* between the two slice centres, geometrically like the slices themselves */
          float z0 = slice_depth(k - 1).y;
          depth = z0 * exp(frac * log(slice_depth(k).y / z0));
        }
      }
    }
    previous = v;
#endif
#if DVR && PREINTEGRATE
    /* the slice's value is its field's mean over the slice: the field is taken linear in
     * depth across it, with that mean and the central slope of its neighbours, limited so
     * that neither edge goes negative; exponential under log scaling (a linear rise from
     * near 0 would spread over decades of t where the table is transparent). With
     * DEPTH_MOMENTS the slope is the slice's own, from its depth moment. */
    float t_front[N_LAYERS];
    float t_back[N_LAYERS];
#if DEPTH_MOMENTS
    if (live) {
      for (int d = 0; d < N_LAYERS; d++) {
        vec3 sums = fetch_sums(i0, i1, f, k, d);
        moment_t(field_value(sums.xy, params[d].w), sums.z, params[d], flags[d].y > 0.5,
                 t_front[d], t_back[d]);
      }
    }
#else
    float v_after[N_LAYERS];
    float ln_after[N_LAYERS];
    for (int d = 0; d < N_LAYERS; d++) {
      v_after[d] = fetch_column(i0, i1, f, k + 1, d, params[d].w);
      ln_after[d] = flags[d].y > 0.5 ? ln_or_zero(v_after[d]) : 0.0;
    }
    if (live) {
      for (int d = 0; d < N_LAYERS; d++) {
        if (flags[d].y > 0.5) {
          exponential_t(v_before[d], v_here[d], v_after[d], vec3(ln_v[d], ln_after[d]),
                        params[d], t_front[d], t_back[d]);
        }
        else {
          float half_rise = clamp(0.25 * (v_after[d] - v_before[d]), -abs(v_here[d]),
                                  abs(v_here[d]));
          t_front[d] = scale_value(v_here[d] - half_rise, params[d], false);
          t_back[d] = scale_value(v_here[d] + half_rise, params[d], false);
        }
      }
    }
#endif
    if (live) {
      float ds_slice = slice.w * length_factor;
#if STOP_DEPTH
      if (stop < slice.z) {   /* a surface inside the slice ends it there */
        float cut = (stop - slice.x) / (slice.z - slice.x);
        ds_slice = (stop - slice.x) * length_factor;
        for (int d = 0; d < N_LAYERS; d++) {   /* (t is linear across the slice) */
          t_back[d] = mix(t_front[d], t_back[d], cut);
        }
      }
#endif
      add_linear_segment(t_front, t_back, ds_slice, params, flags, colour, tau, trans);
      if (depth == BACKGROUND_DEPTH && trans < DEPTH_TRANSMITTANCE) {
        depth = depth_here;
      }
    }
#if !DEPTH_MOMENTS
    for (int d = 0; d < N_LAYERS; d++) {
      v_before[d] = v_here[d];
      v_here[d] = v_after[d];
      ln_v[d] = vec2(ln_v[d].y, ln_after[d]);
    }
#endif
#endif
#if (DVR && !PREINTEGRATE) || COLUMN
    float dtau = 0.0;
    vec3 emitted = vec3(0.0);   /* sum dtau_d rgb_d */
    for (int d = 0; d < N_LAYERS; d++) {
#if ISO_COUNT > 0
      float value = v;
#else
      float value = fetch_column(i0, i1, f, k, d, params[d].w);
#endif
#if COLUMN
      vec2 sum = d % 2 == 0 ? columns[d / 2].xy : columns[d / 2].zw;
      add_optical_depth(sum, value * ds);   /* (the same compensated sum) */
      if (d % 2 == 0) {
        columns[d / 2].xy = sum;
      } else {
        columns[d / 2].zw = sum;
      }
#endif
#if DVR && !PREINTEGRATE
      float t = scale_value(value, params[d], flags[d].y > 0.5);
      if (!live || (flags[d].z > 0.5 && t <= 0.0)) {
        continue; /* below the range and the table starts transparent: nothing to add */
      }
      vec4 rgba = lut_lookup(t, d, int(flags[d].x));
      float dtau_d = optical_depth(rgba.a, ds * params[d].z);
      dtau += dtau_d;
#if N_LAYERS == 1
      emitted = rgba.rgb;   /* (one medium: its own colour, no division) */
#else
      emitted += dtau_d * rgba.rgb;
#endif
#endif
    }
#if DVR && !PREINTEGRATE
    if (dtau > 0.0) {
#if N_LAYERS > 1
      emitted /= dtau;
#endif
      colour += trans * one_minus_exp(dtau) * emitted;
      add_optical_depth(tau, dtau);
      trans = exp(-tau.x);
      if (depth == BACKGROUND_DEPTH && trans < DEPTH_TRANSMITTANCE) {
        depth = depth_here;
      }
    }
#endif
#endif
    if (trans < TERMINATE_TRANSMITTANCE) {
#if COLUMN
      live = false;   /* colour is done; the column sums go on to the end */
#else
      break; /* early ray termination: what is left changes the pixel by < trans */
#endif
    }
  }
  frag_colour = vec4(colour, 1.0 - trans);
  frag_aux = vec4(depth, trans, tau);
#if COLUMN
  frag_column0 = columns[0];
  frag_column1 = columns[1];
#endif
}
