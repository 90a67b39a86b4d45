/* The point sprite of one block instance (a particle in a block of BLOCK_SLICES slices:
 * pixel_mass_vert.glsl, ray_block_vert.glsl) over its box of pixels (first x, y; width,
 * height), and the box's part it covers (first x, y; stop x, y) for its fragments to
 * clip to. */
vec4 block_sprite(vec4 box)
{
  /* The sprite covers only the box's part inside the image: its centre then never leaves
   * the clip volume, where a hardware GPU may discard the whole point (a particle centred
   * just off the image's edge would lose the pixels it reaches inside). A box wider than
   * the largest point the device draws (max_point) is covered by sprite_parts^2 sprites,
   * one per draw: this draw's is square sprite_part of that tiling. */
  vec2 inside_lo = max(box.xy, vec2(0.0));
  vec2 inside_hi = min(box.xy + box.zw, vec2(grid_res));
  vec2 part_lo = inside_lo + vec2(sprite_part % sprite_parts, sprite_part / sprite_parts)
                             * max_point;
  vec2 part_hi = min(inside_hi, part_lo + max_point);
  vec2 mid = 0.5 * (part_lo + part_hi) + corner;   /* (corner: the one vertex, at 0) */
  gl_Position = vec4(mid / grid_res * 2.0 - 1.0, 0.0, 1.0);
  gl_PointSize = min(max(part_hi.x - part_lo.x, part_hi.y - part_lo.y), max_point);
  if (any(lessThanEqual(part_hi, part_lo))) {   /* this part holds none of the box */
    gl_Position = vec4(2.0, 2.0, 0.0, 1.0);
    gl_PointSize = 1.0;
  }
#if EMULATE_POINT_CLIPPING   /* (tests: what hardware may do to a centre off the image) */
  if (any(lessThan(mid, vec2(0.0))) || any(greaterThan(mid, vec2(grid_res)))) {
    gl_Position = vec4(2.0, 2.0, 0.0, 1.0);
  }
#endif
  return vec4(part_lo, part_hi);   /* (a wider sprite's other pixels are another's) */
}
