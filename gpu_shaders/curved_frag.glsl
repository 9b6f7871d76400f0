/* SPDX-License-Identifier: GPL-3.0-or-later */
/* The curved march: one fragment per pixel and face polytope
 * (core/curved_shell.py).  The pixel's ray is traced only through this face's
 * displaced volume, from the polytope's entry to its exit, as straight chords
 * in texture space between exactly inverted points (lib_curved.glsl); each
 * chord is searched by the method (PD_SEARCH, the one search signature).
 * A fragment without a hit in its face is discarded; the depth test then keeps
 * the nearest hit over faces and objects, so silhouettes and occlusion between
 * faces are right by construction. */

/* A chord descends when its z falls by more than this fraction of its uv
 * length (the flat march's rule, make_tex_ray): below it the walk is exact. */
#define DESCENT_SLOPE 1e-6

void main()
{
  SearchStats st = SearchStats(0.0, 0.0, 0.0);
  vec3 ow, dw;
  camera_ray(gl_FragCoord.xy, ow, dw);
  vec3 o = (u_disp_from_world * vec4(ow, 1.0)).xyz;
  vec3 d = mat3(u_disp_from_world) * dw;
  int face = int(v_face + 0.5);
  FacePatch f = load_face(face);
  float t_in, t_out;
  if (!face_interval(f, o, d, t_in, t_out) || t_out <= 0.0) {
    discard;
  }
  /* The polytope's front side starts the ray; its back side only when the
   * ray starts inside it (camera or near plane in the shell). */
  if (!gl_FrontFacing && t_in > 0.0) {
    discard;
  }
  t_in = max(t_in, 0.0);
  int chords = clamp(int(ceil(length(d) * (t_out - t_in) * f.chord_constant)), 1, CURVED_MAX_CHORDS);
  float dt = (t_out - t_in) / float(chords);

  vec3 x_a = o + t_in * d;
  vec3 std_a = patch_affine_guess(f, x_a);
  patch_invert(f, x_a, std_a, NEWTON_STEPS_FIRST);
  vec3 tex_a = patch_tex(f, std_a);
  /* Flip tangent / bitangent: the ray's motion across the surface mirrored
   * about the point where it enters the face's polytope (flip_direction). */
  vec3 flip_origin = tex_a;
  bool entered = false, hit = false;
  float t_hit = 0.0;
  vec3 tex_hit = vec3(0.0), std_hit = vec3(0.0);
  for (int k = 0; k < CURVED_MAX_CHORDS && k < chords && !hit; ++k) {
    float t_a = t_in + float(k) * dt, t_b = t_in + float(k + 1) * dt;
    vec3 std_b = std_a;
    patch_invert(f, o + t_b * d, std_b, NEWTON_STEPS);
    vec3 tex_b = flip_origin + flip_direction(patch_tex(f, std_b) - flip_origin);
    int entry;
    vec2 part = chord_in_domain(f.kind, std_a.xy, std_b.xy, tex_a.z, tex_b.z, entry);
    if (part.x <= part.y) {
      vec3 p0 = mix(tex_a, tex_b, part.x);
      vec3 e = mix(tex_a, tex_b, part.y) - p0;
      /* A repeating image is searched from the tile the chord starts in. */
      vec2 tile = u_wrap == WRAP_REPEAT ? floor(p0.xy) : vec2(0.0);
      vec3 o_s = vec3(p0.xy - tile, p0.z);
      bool wall_hit = false;
      if (!entered) {
        entered = true;
        /* Entering this face under its surface: from the floor, past an open
         * edge, or through an edge where the neighbour's sheet meets this one
         * (same UVs) it is a miss: the ray was under the sheet already (a
         * nearer face holds its hit, or it is under an open sheet, as on the flat
         * march).  Through a UV seam the two sheets can stand at different
         * heights; Cycles stitches the step, and the ray meets it at its entry. */
#ifdef PD_BUMP_ONLY
        bool under = o_s.z < u_base_z;
#else
        bool under = above_surface(o_s, st) < 0.0;
#endif
        if (under) {
          bool seam = entry >= 0 && entry < 4 && (f.seam_edges & (1 << entry)) != 0;
          if (!seam) {
            discard;
          }
          wall_hit = true;
        }
      }
      bool h = false;
      float frac = 0.0;
      /* The chord ends on the shell floor when it was clipped there: under the surface. */
      bool floor_end = part.y < 1.0 && abs(mix(tex_a.z, tex_b.z, part.y)) < 1e-6;
      if (wall_hit) {
        h = true;
        frac = 0.0;
      }
      else if (e.z < -DESCENT_SLOPE * length(e.xy)) {
        float drop = -e.z;
#ifdef PD_BUMP_ONLY
        h = p0.z >= u_base_z && p0.z - drop <= u_base_z;
        frac = h ? (p0.z - u_base_z) / drop : 0.0;
#else
        float th = PD_SEARCH(o_s, e / drop, 0.0, drop, floor_end, st, h);
        frac = th / drop;
#endif
      }
      else if (length(e) > 0.0) {
        float len = length(e);
        float th = search_cells(o_s, e / len, 0.0, len, false, st, h);
        frac = th / len;
      }
      if (h) {
        hit = true;
        float alpha = mix(part.x, part.y, clamp(frac, 0.0, 1.0));
        t_hit = mix(t_a, t_b, alpha);
        tex_hit = mix(tex_a, tex_b, alpha);
        std_hit = mix(std_a, std_b, alpha);
      }
    }
    std_a = std_b;
    tex_a = tex_b;
  }
  if (!hit) {
    discard;
  }
  vec3 world = ow + t_hit * dw;
  if (clipped_by_view_planes(world)) {
    discard;
  }
  vec4 clip = u_view_proj * vec4(world, 1.0);
  gl_FragDepth = clamp(clip.z / clip.w * 0.5 + 0.5, 0.0, 1.0);

  /* One Newton step settles (s, t) at the hit point for shading. */
  patch_invert(f, o + t_hit * d, std_hit, 1);
  vec2 g = height_gradient(tex_hit.xy);
  vec3 n_disp = displaced_normal(f, std_hit.xy, tex_hit.z, g);
  /* Normals map with the inverse transpose of displacement -> world. */
  vec3 n_world = normalize(transpose(mat3(u_disp_from_world)) * n_disp);
  vec3 light_disp = mat3(u_disp_from_world) * u_light_dir.xyz;
  vec3 light_tex = tex_direction(f, std_hit, light_disp);
  vec2 tile = u_wrap == WRAP_REPEAT ? floor(tex_hit.xy) : vec2(0.0);
  float vis = light_visibility(vec3(tex_hit.xy - tile, tex_hit.z), light_tex, st);
  vec3 rgb = shade(n_world, tex_hit.xy, vis);
#ifdef PD_FULL_OUTPUTS
  out_color = vec4(rgb, max(-(u_view * vec4(world, 1.0)).z, PD_TINY));
  out_surface = vec4(tex_hit, t_hit);
  out_position = vec4(world, u_curved.z);
  out_normal = vec4(n_world, float(chords));
  out_stats = vec4(st.fetches, st.iterations, 0.0, t_out);
  out_ray_dir = vec4(d, float(face));
#else
  out_color = vec4(rgb, 1.0);
#endif
}
