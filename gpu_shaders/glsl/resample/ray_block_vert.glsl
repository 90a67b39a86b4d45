/* One vertex of a point list = one particle in one block of BLOCK_SLICES slices of a ray
 * rule that averages along the pixel's ray (the column and Gauss rules, SEGMENT_RULE) on
 * the software profile (gpu_shaders/device/profile.py; the pixel-mass rule's blocks:
 * pixel_mass_vert.glsl): a point sprite over the particle's box, every pixel whose ray
 * can meet its support at any depth. Each fragment writes the kernel's average along its
 * ray over each slice of the block the instance's mask names (resample_frag.glsl,
 * RAY_BLOCKS: the column rule's partial column at the block's seven faces, not two per
 * slice; the Gauss rules' nodes from each slice's faces) into that slice's scratch
 * target, the block's scratch layer by gl_Layer where LAYERED is 1. The same values as
 * the per-pair quads of resample_vert.glsl. */
float face_depth(int slice, float centre_depth, float inv_h, bool back)
{
  /* a slice's front (or back) face, depth from the particle's centre in units of h, as
   * resample_vert.glsl takes it (float64 on the CPU; row 0 is a ghost) */
  vec4 depths = texelFetch(slice_depths, texel_of(slice + 1), 0);
  return ((back ? depths.z : depths.x) - centre_depth) * inv_h;
}

void main()
{
  /* the particle, the block's first slice, the mask of its slices drawn, its scratch
   * layer */
  int instance = first_instance + gl_VertexID;
  vec4 row = texelFetch(pairs, texel_of(instance), 0);
  int pid = int(row.x);
  int first = int(row.y);
  int drawn = int(row.z);
  vec4 p = texelFetch(particle_view, texel_of(pid), 0);   /* x, y, depth, h */
  float inv_h = 1.0 / p.w;
  vec4 weights = texelFetch(particle_weight, texel_of(pid), 0);
  v_weights = weights.xy * (1.0 - weights.z);   /* the ray rules' share (resample_vert) */
  v_ray_centre = vec3(p.xy, plane_scale(p.z)) * inv_h;
  /* face i is slice i's front and slice i - 1's back (the same float64 depth); only the
   * faces of the slices drawn are read (a block may reach past the grid's last slice) */
  float f[BLOCK_SLICES + 1];
  for (int i = 0; i <= BLOCK_SLICES; i++) {
    f[i] = 0.0;
  }
  for (int i = 0; i < BLOCK_SLICES; i++) {
    if (((drawn >> i) & 1) != 0) {
      f[i] = face_depth(first + i, p.z, inv_h, false);
      f[i + 1] = face_depth(first + i, p.z, inv_h, true);
    }
  }
  v_faces_0_3 = vec4(f[0], f[1], f[2], f[3]);
  v_faces_4_6 = vec3(f[4], f[5], f[6]);
  v_drawn = drawn;
  v_box = block_sprite(texelFetch(ray_boxes, texel_of(pid), 0));
#if LAYERED
  gl_Layer = int(row.w);
#endif
}
