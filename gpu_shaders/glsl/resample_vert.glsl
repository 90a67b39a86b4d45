/* One instance = one (particle, slice) pair: a quad over every pixel whose ray can meet the
 * particle's support inside the slice's depth interval [z0, z1] (point sampling: its
 * centre plane; the Gauss rules: between their outer nodes' planes), routed to that slice
 * with gl_Layer (relative to the resident slab) where LAYERED is 1; where it is 0 the
 * draw's framebuffer is that one slice's layer.
 * Pair and particle data come from RGBA32F/RG32F textures TEX_WIDTH wide; slice depths
 * (front, centre, back) were computed in float64 on the CPU. */
void main()
{
  vec2 pair = texelFetch(pairs, texel_of(gl_InstanceID), 0).xy;
  int pid = int(pair.x);
  int k = int(pair.y);
  vec4 p = texelFetch(particle_view, texel_of(pid), 0);     /* x, y, depth, h */
  /* front, centre, back depth and thickness (float64 on the CPU); row 0 is a ghost */
  vec4 depths = texelFetch(slice_depths, texel_of(k + 1), 0);
  float inv_h = 1.0 / p.w;
#if RAW_PAIR
  v_centre = p.xyz;
  v_inv_h = inv_h;
  v_depths = depths;
#endif
  vec4 weights = texelFetch(particle_weight, texel_of(pid), 0);
  /* the whole weight: a particle with a pixel-mass share (weights.z) is drawn by RULE_MASS
   * alone, whose fragments blend that share with one ray per pixel */
  v_weights = weights.xy;
#if BLEND
  v_mass_share = weights.z;
#endif
#if SEGMENT_RULE   /* segment_average's, in units of h */
  v_ray_centre = vec3(p.xy, spread(p.z)) * inv_h;
  vec2 faces = (depths.xz - p.z) * inv_h;   /* the slice's, depth from the centre */
#if SEGMENT_RULE == RULE_COLUMN
  v_faces = faces;
#else   /* the Gauss-Legendre nodes' depth planes, outer ones in x and z (GAUSS2: y = z) */
  float node = SEGMENT_RULE == RULE_GAUSS3 ? 0.3872983346207417 : 0.2886751345948129;
  v_nodes = 0.5 * (faces.x + faces.y)
            + vec3(-node, SEGMENT_RULE == RULE_GAUSS3 ? 0.0 : node, node) * (faces.y - faces.x);
#endif
#endif
  float R = SUPPORT * p.w;
#if RULE == RULE_POINT   /* the centre plane only */
  float z_lo = depths.y, z_hi = depths.y;
#elif RULE == RULE_MASS   /* a pixel's mass: its share over the whole support, any slice */
  float z_lo = max(p.z - R, 0.5 * p.z), z_hi = p.z + R;
#elif RULE == RULE_GAUSS2 || RULE == RULE_GAUSS3
  /* the outer Gauss nodes' planes: w is sampled nowhere else, so a ray that meets the
   * support only between them and the faces adds nothing */
  float z_lo = p.z + v_nodes.x * p.w, z_hi = p.z + v_nodes.z * p.w;
#else
  float z_lo = depths.x, z_hi = depths.z;
#endif
#if RULE == RULE_MASS
  float radius = R;
#else
  float dz = max(max(z_lo - p.z, p.z - z_hi), 0.0);         /* nearest depth of the slice */
  float radius = sqrt(max(R * R - dz * dz, 0.0));
#endif
  /* rays x = a g(z) (g = z, or 1 when orthographic) meet the support where
   * |a g(z) - p.xy| <= radius for some z in [z_lo, z_hi] */
  float g_lo = mix(1.0, z_lo, perspective), g_hi = mix(1.0, z_hi, perspective);
  vec2 a_lo = min((p.xy - radius) / g_lo, (p.xy - radius) / g_hi);
  vec2 a_hi = max((p.xy + radius) / g_lo, (p.xy + radius) / g_hi);
  vec2 half_res = 0.5 * grid_res;
  /* quad_margin pixels of margin: every pixel centre whose ray the support reaches is
   * inside (a margin far above rounding; resample.QUAD_MARGIN), and for pixel masses every
   * pixel whose area it reaches (half a pixel more) */
  vec2 s_lo = ((a_lo - shift_xy) / tan_xy + 1.0) * half_res - quad_margin;
  vec2 s_hi = ((a_hi - shift_xy) / tan_xy + 1.0) * half_res + quad_margin;
#if RULE == RULE_MASS && MASS_TILES
  /* the particle's tile: its box of pixels (float64 on the CPU, the one its pixel masses
   * were computed for) bounds the quad, so no fragment reads past it, and the slice's
   * share of the mass, once per pair. (The tile is the widest particle's size: the
   * particle's own box draws fewer fragments.) */
  vec4 tile = texelFetch(mass_tiles, texel_of(pid), 0);
  s_lo = max(s_lo, tile.xy);
  s_hi = min(s_hi, tile.xy + float(tile_size));
  v_tile = tile.zw - tile.xy;
  v_depth_share = depth_share_per_volume(p.xyz, inv_h, depths);
#endif
  vec2 s = mix(s_lo, s_hi, 0.5 * corner + 0.5);
  gl_Position = vec4(s / grid_res * 2.0 - 1.0, 0.0, 1.0);
#if LAYERED
  gl_Layer = k - layer_base; /* the slab's texture holds slices layer_base... */
#endif
}
