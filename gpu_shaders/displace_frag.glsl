/* SPDX-License-Identifier: GPL-3.0-or-later */
/* Pass 2, full resolution: each pixel searches its own ray, inside its
 * block's interval when the interval grid is on and the block's interval
 * belongs to the same texture-space map, else over the whole shell.
 * PD_SEARCH is defined by the assembler to the method's search function. */

void main()
{
  SearchStats st = SearchStats(0.0, 0.0, 0.0);
  vec3 ow, dw;
  camera_ray(gl_FragCoord.xy, ow, dw);
  vec3 o_tex = affine_point(v_tex0, v_tex1, v_tex2, ow);
  vec3 d_tex = affine_vector(v_tex0, v_tex1, v_tex2, dw);
  TexRay r;
  if (redundant_floor_fragment(near_point(o_tex, d_tex)) || !make_tex_ray(o_tex, d_tex, r)) {
    discard;
  }
  /* A ray that starts under the surface anywhere but the shell top came in
   * through the side of the shell or from a camera under the displaced sheet:
   * the sheet is open there, as the subdivided mesh is, so it is a miss. */
  if (r.o.z < 1.0 && above_surface(r.o, st) < 0.0) {
    discard;
  }
  float t_lo = 0.0, t_hi = r.t_end;
  bool bracketed = r.floor_end;
  float used_interval = 0.0;
#ifdef PD_INTERVAL
  vec4 block = texelFetch(u_intervals, ivec2(gl_FragCoord.xy) / u_block, 0);
  /* The block's bounds hold for the whole line of each pixel ray; a ray whose
   * search starts below z_near (entering through the shell's side, or from a
   * camera inside the shell) may have crossed the surface before its start. */
  if (block.w > 0.5 && block.z == v_tri && r.descending && r.o.z >= block.x) {
    /* Interval in heights [z_far, z_near]; with d.z = -1, t = o.z - z. */
    float lo = max(r.o.z - block.x, 0.0);
    float hi = r.o.z - block.y;
    if (hi <= r.t_end) {
      bracketed = true;
      t_hi = max(hi, lo);
    }
    t_lo = min(lo, t_hi);
    used_interval = 1.0;
  }
#endif
  bool hit = false;
  float t;
  /* A repeating image is searched from the tile the ray starts in: cell
   * coordinates stay small, so float32 keeps its sub-texel precision. */
  vec3 o_search = r.o;
  if (u_wrap == WRAP_REPEAT) {
    o_search.xy -= floor(o_search.xy);
  }
  /* Fade to normal mapping with distance (the last fifth of u_fade_distance
   * blends the searched hit into the base surface's; past it no search runs). */
  float fade = 0.0;
  if (u_fade_distance > 0.0) {
    vec3 entry_world = affine_point(v_world0, v_world1, v_world2, r.o);
    float distance = -(u_view * vec4(entry_world, 1.0)).z;
    fade = clamp((distance - 0.8 * u_fade_distance) / (0.2 * u_fade_distance), 0.0, 1.0);
  }
  if (fade >= 1.0) {
    t = search_bump(o_search, r.d, 0.0, r.t_end, bracketed, st, hit);
  }
  else if (r.descending) {
    /* One call for pixels inside and outside their block's interval: a SIMD group holding both would
     * run two searches' loops (a whole-shell max-mip beside the interval's walk cost the interval grid
     * ~20% of its frame on llvmpipe, bench/stages.py; the per-range inner choice already takes max-mip
     * after a few cells on a long range). */
    t = PD_SEARCH(o_search, r.d, t_lo, t_hi, bracketed, st, hit);
    if (fade > 0.0) {
      bool base_hit;
      t = mix(t, search_bump(o_search, r.d, 0.0, r.t_end, bracketed, st, base_hit), fade);
    }
  }
  else {
    t = search_cells(o_search, r.d, t_lo, t_hi, false, st, hit);
  }
  if (!hit) {
#ifdef PD_FULL_OUTPUTS
    if (st.budget_ends > 0.0) {
      /* A walk gave up: a miss (alpha 0), written at the search's start so it is counted and shown. */
      vec3 world_start = affine_point(v_world0, v_world1, v_world2, r.o + t_lo * r.d);
      vec4 clip_start = u_view_proj * vec4(world_start, 1.0);
      gl_FragDepth = clamp(clip_start.z / clip_start.w * 0.5 + 0.5, 0.0, 1.0);
      out_color = vec4(0.0);
      out_surface = vec4(0.0);
      out_position = vec4(world_start, v_tri);
      out_normal = vec4(0.0, 0.0, 0.0, r.o.x);
      out_stats = vec4(st.fetches, st.iterations, float(MARK_FLAT_ORIGIN | MARK_BUDGET_END), r.o.y);
      out_ray_dir = vec4(r.d, r.t_end);
      return;
    }
#endif
    discard;
  }
  vec3 p = r.o + t * r.d;
  vec3 world = affine_point(v_world0, v_world1, v_world2, p);
  if (clipped_by_view_planes(world)) {
    discard; /* the hit lies beyond a plane of the view's clipping region */
  }
  vec4 clip = u_view_proj * vec4(world, 1.0);
  gl_FragDepth = clamp(clip.z / clip.w * 0.5 + 0.5, 0.0, 1.0);

  /* Normal: the height gradient is a covector, so it maps to world space by
   * the transpose of the world -> texture linear part. */
  vec2 g = height_gradient(p.xy);
  vec3 n_tex = vec3(-g, 1.0);
  vec3 n_world = normalize(vec3(dot(vec3(v_tex0.x, v_tex1.x, v_tex2.x), n_tex),
                                dot(vec3(v_tex0.y, v_tex1.y, v_tex2.y), n_tex),
                                dot(vec3(v_tex0.z, v_tex1.z, v_tex2.z), n_tex)));
  vec3 light_tex = affine_vector(v_tex0, v_tex1, v_tex2, u_light_dir.xyz);
  float vis = light_visibility(p, light_tex, st);
  vec3 rgb = shade(n_world, p.xy, vis);
#ifdef PD_FULL_OUTPUTS
  /* Six attachments at most (Blender's limit): the ray origin is p - t d, and
   * alpha carries the view depth, which is > 0 on every hit. */
  out_color = vec4(rgb, max(-(u_view * vec4(world, 1.0)).z, PD_TINY));
  out_surface = vec4(p, t);
  out_position = vec4(world, v_tri);
  /* The ray origin itself (x in normal.w, y in stats.w), so the evaluation
   * traces exactly the ray searched: rebuilt as p - t d it would be off by
   * half an ulp of p, which on maps with unit steps between neighbouring
   * texels moves a ridge's height by 1e-5 and flips hits.  stats.z holds
   * the pixel's MARK_* bits (gpu_shaders/interface.PIXEL_MARKS; the curved
   * march writes 0 there and its own data in .w). */
  out_normal = vec4(n_world, r.o.x);
  int marks = MARK_FLAT_ORIGIN | (used_interval > 0.5 ? MARK_USED_INTERVAL : 0);
  out_stats = vec4(st.fetches, st.iterations, float(marks), r.o.y);
  out_ray_dir = vec4(r.d, r.t_end);
#else
  out_color = vec4(rgb, 1.0);
#endif
}
