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

/* PD_COUNT_FRAGMENTS (evaluation): a fragment that would be discarded or shaded adds
 * (1, searched its face (not entered under its sheet), found a hit, chords walked) to the additively
 * blended colour target instead. */
#ifdef PD_COUNT_FRAGMENTS
#  define END_FRAGMENT(traced, found, walked) \
    { \
      out_color = vec4(1.0, (traced) ? 1.0 : 0.0, (found) ? 1.0 : 0.0, float(walked)); \
      return; \
    }
#else
#  define END_FRAGMENT(traced, found, walked) discard
#endif

/* Whether the texture-space point p (a face's entry) lies under the face's sheet; `bump`: under the base
 * sheet, the surface normal mapping draws. */
bool entered_under(vec3 p, bool bump, inout SearchStats st)
{
  if (bump) {
    return p.z < u_base_z;
  }
  /* A repeating image is searched from the tile the point lies in. */
  vec2 tile = u_wrap == WRAP_REPEAT ? floor(p.xy) : vec2(0.0);
  return above_surface(vec3(p.xy - tile, p.z), st) < 0.0;
}

/* trace_face's answers. */
#define FACE_MISS 0
#define FACE_HIT 1
#define FACE_UNDER 2 /* entered under its sheet, not through a UV seam: no hit in this face */

/* The ray's first hit in the face's volume, from its entry (t_in; std_a, tex_a inverted there) to t_out in
 * `chords` chords; `bump`: the base sheet (z = u_base_z) instead of the relief, as normal mapping meets it.
 * `walked` counts the chords.  With PD_BACK_SIDES a ray that enters under the sheet meets it from below
 * where it first rises through it (`back`), as Cycles renders a sheet's back side. */
int trace_face(FacePatch f, vec3 o, vec3 d, float t_in, float t_out, int chords, vec3 std_a, vec3 tex_a,
               bool located, bool bump, inout SearchStats st, inout int walked, out float t_hit, out vec3 tex_hit,
               out vec3 std_hit, out bool back)
{
  back = false;
  float dt = (t_out - t_in) / float(chords);
  /* Flip tangent / bitangent: the ray's motion across the surface mirrored
   * about the point where it enters the face's polytope (flip_direction). */
  vec3 flip_origin = tex_a;
  bool entered = false, hit = false;
  bool located_a = located;
  t_hit = 0.0;
  tex_hit = vec3(0.0);
  std_hit = vec3(0.0);
  for (int k = 0; k < CURVED_MAX_CHORDS && k < chords && !hit; ++k) {
    ++walked;
    float t_a = t_in + float(k) * dt, t_b = t_in + float(k + 1) * dt;
    vec3 std_b = std_a;
    bool located_b = patch_locate(f, o + t_b * d, std_b, NEWTON_STEPS);
    vec3 tex_b = flip_origin + flip_direction(patch_tex(f, std_b) - flip_origin);
    int entry;
    vec2 part = chord_in_domain(f.kind, std_a.xy, std_b.xy, tex_a.z, tex_b.z, entry);
    /* A chord with an end Newton could not place is not searched (nor the face entered there). */
    if (!(located_a && located_b)) {
      part = vec2(1.0, 0.0);
    }
    located_a = located_b;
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
        if (entered_under(p0, bump, st)) {
          /* The base sheets meet without a step across a seam. */
          bool seam = !bump && entry >= 0 && entry < 4 && (f.seam_edges & (1 << entry)) != 0;
#ifdef PD_BACK_SIDES
          /* A seam's step only where the ray comes from above the neighbour's sheet; from under both
           * (the sheets met from below) it rises through this one (as core/curved_reference.py). */
          int across = seam ? int(f.neighbours[entry]) : -1;
          if (across >= 0) {
            FacePatch g = load_face(across);
            vec3 x = o + mix(t_a, t_b, part.x) * d;
            vec3 std_g = patch_affine_guess(g, x);
            patch_invert(g, x, std_g, NEWTON_STEPS_FIRST);
            seam = !entered_under(patch_tex(g, std_g), false, st);
          }
#endif
          if (!seam) {
#ifdef PD_BACK_SIDES
            back = true;
#else
            return FACE_UNDER;
#endif
          }
          else {
            wall_hit = true;
          }
        }
      }
      bool h = false;
      float frac = 0.0;
      /* The chord ends on the shell floor when it was clipped there: under the surface. */
      bool floor_end = part.y < 1.0 && abs(mix(tex_a.z, tex_b.z, part.y)) < 1e-6;
      bool descends = !back && e.z < -DESCENT_SLOPE * length(e.xy);
      if (wall_hit) {
        h = true;
        frac = 0.0;
      }
      else if (bump) {
        if (back) {
          h = e.z > 0.0 && p0.z <= u_base_z && p0.z + e.z >= u_base_z;
          frac = h ? (u_base_z - p0.z) / e.z : 0.0;
        }
        else if (descends) {
          h = p0.z >= u_base_z && p0.z + e.z <= u_base_z;
          frac = h ? (p0.z - u_base_z) / -e.z : 0.0;
        }
      }
      else if (descends) {
        float drop = -e.z;
        float th = PD_SEARCH(o_s, e / drop, 0.0, drop, floor_end, st, h);
        frac = th / drop;
      }
      else if (length(e) > 0.0) {
        /* A chord that does not descend, or one under the sheet (its back side, from below): the exact
         * cell walk, one call for both (a SIMD group runs every search call site a chord may take). */
        float len = length(e);
        float th = search_cells_side(o_s, e / len, 0.0, len, false, back, st, h);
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
  return hit ? FACE_HIT : FACE_MISS;
}

void main()
{
  SearchStats st = SearchStats(0.0, 0.0, 0.0);
  vec3 ow, dw;
  camera_ray(gl_FragCoord.xy, ow, dw);
  vec3 o = (u_disp_from_world * vec4(ow, 1.0)).xyz;
  vec3 d = mat3(u_disp_from_world) * dw;
  int face = int(v_face + 0.5);
  FacePatch f = unpack_face(CURVED_FACE_INPUTS(face));
  float t_in, t_out;
  if (!face_interval(f, o, d, t_in, t_out) || t_out <= 0.0) {
    END_FRAGMENT(false, false, 0);
  }
  /* The polytope's front side starts the ray; its back side only when the
   * ray starts inside it (camera or near plane in the shell). */
  if (!gl_FrontFacing && t_in > 0.0) {
    END_FRAGMENT(false, false, 0);
  }
  t_in = max(t_in, 0.0);
  /* The face's chord budget for a ray this long (its measured constant, core/curved_shell.py). */
  int chords = clamp(int(ceil(length(d) * (t_out - t_in) * f.chord_constant)), 1, CURVED_MAX_CHORDS);

  vec3 x_a = o + t_in * d;
  vec3 std_a = patch_affine_guess(f, x_a);
  bool located = patch_invert(f, x_a, std_a, NEWTON_STEPS_FIRST) <=
                 NEWTON_RESIDUAL_MAX * (u_d_range.y - u_d_range.x);
  vec3 tex_a = patch_tex(f, std_a);
  /* Fade to normal mapping with distance, as on the flat march (the last fifth of u_fade_distance blends
   * the relief's hit into the base sheet's; past it only the base sheet is met). */
  float fade = 0.0;
  if (u_fade_distance > 0.0) {
    float distance = -(u_view * vec4(ow + t_in * dw, 1.0)).z;
    fade = clamp((distance - 0.8 * u_fade_distance) / (0.2 * u_fade_distance), 0.0, 1.0);
  }
#ifdef PD_BUMP_ONLY
  fade = 1.0;
#endif
  /* A ray that starts in the face's volume under its sheet is a miss (see the entry rule in trace_face),
   * decided here before any chord is inverted: the polytopes behind a nearer hit are mostly entered so. */
#ifndef PD_BACK_SIDES
  if (located && in_face_volume(f.kind, std_a.xy, tex_a.z) && entered_under(tex_a, fade >= 1.0, st)) {
    END_FRAGMENT(false, false, 0);
  }
#endif
  int walked = 0;
  float t_hit = 0.0;
  vec3 tex_hit = vec3(0.0), std_hit = vec3(0.0);
  bool back;
  int found = trace_face(f, o, d, t_in, t_out, chords, std_a, tex_a, located, fade >= 1.0, st, walked, t_hit,
                         tex_hit, std_hit, back);
  if (found == FACE_UNDER) {
    END_FRAGMENT(false, false, walked);
  }
  bool hit = found == FACE_HIT;
  if (hit && fade > 0.0 && fade < 1.0) {
    float t_base;
    vec3 tex_base, std_base;
    int more = 0;
    bool back_base;
    if (trace_face(f, o, d, t_in, t_out, chords, std_a, tex_a, located, true, st, more, t_base, tex_base,
                   std_base, back_base) == FACE_HIT)
    {
      t_hit = mix(t_hit, t_base, fade);
      tex_hit = mix(tex_hit, tex_base, fade);
      std_hit = mix(std_hit, std_base, fade);
    }
  }
  if (!hit) {
    END_FRAGMENT(true, false, walked);
  }
  vec3 world = ow + t_hit * dw;
  if (clipped_by_view_planes(world)) {
    END_FRAGMENT(true, false, walked);
  }
#ifdef PD_COUNT_FRAGMENTS
  END_FRAGMENT(true, true, walked);
#endif
  vec4 clip = u_view_proj * vec4(world, 1.0);
  gl_FragDepth = clamp(clip.z / clip.w * 0.5 + 0.5, 0.0, 1.0);

  /* One Newton step settles (s, t) at the hit point for shading. */
  patch_invert(f, o + t_hit * d, std_hit, 1);
  vec2 g = height_gradient(tex_hit.xy);
  vec3 n_disp = displaced_normal(f, std_hit.xy, tex_hit.z, g);
  /* Normals map with the inverse transpose of displacement -> world. */
  /* The back side shades with the normal turned to the viewer, as Cycles flips a back-facing hit's. */
  vec3 n_world = normalize(transpose(mat3(u_disp_from_world)) * n_disp) * (back ? -1.0 : 1.0);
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
