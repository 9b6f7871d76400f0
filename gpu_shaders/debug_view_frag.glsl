/* SPDX-License-Identifier: GPL-3.0-or-later */
/* The viewport's debug views (render/debug_views.py): one buffer of the march
 * pass's full outputs (or the exact-reference error) through a colour ramp,
 * drawn only where the march pass found a hit, at the hit's depth, so the
 * rest of the scene hides it and is hidden by it as with the shaded view.
 *
 * Modes (DEBUG_* #defines from gpu_shaders/interface.DEBUG_VIEWS):
 *   DEBUG_STEPS:     height fetches of pass 2 plus pass 1's amortised over
 *                    its block, 0 .. u_scale;
 *   DEBUG_INTERVALS: width z_near - z_far of the pixel's block (shell
 *                    heights), 0 .. u_scale; blocks pass 1 could not bound
 *                    in FLAGGED;
 *   DEBUG_DEPTH:     view depth, u_depth_range.x .. y;
 *   DEBUG_ERROR:     uv error in texels against the exact hit, 0 .. u_scale; a
 *                    hit where the exact ray has none in FLAGGED; a pixel
 *                    where a walk ran out of iterations (a miss, marked
 *                    MARK_BUDGET_END, drawn at the search's start) in GAVE_UP. */

#define FLAGGED vec3(1.0, 0.0, 1.0) /* magenta: outside every ramp colour */
#define GAVE_UP vec3(1.0, 1.0, 1.0) /* white: outside every ramp colour, and not FLAGGED */

/* Piecewise linear through five stops (blue, cyan, green, yellow, red), the
 * same stops as debug_views.RAMP, so tests can compute the expected colour. */
vec3 ramp(float x)
{
  const vec3 stops[5] = vec3[5](vec3(0.0, 0.0, 1.0), vec3(0.0, 1.0, 1.0), vec3(0.0, 1.0, 0.0),
                                vec3(1.0, 1.0, 0.0), vec3(1.0, 0.0, 0.0));
  float s = clamp(x, 0.0, 1.0) * 4.0;
  int i = min(int(s), 3);
  return mix(stops[i], stops[i + 1], s - float(i));
}

void main()
{
  ivec2 px = ivec2(gl_FragCoord.xy);
  vec4 color = texelFetch(u_color, px, 0);
  bool gave_up = (int(texelFetch(u_stats, px, 0).z) & MARK_BUDGET_END) != 0;
  if (color.a <= 0.0 && !(gave_up && u_mode == DEBUG_ERROR)) {
    discard; /* alpha is the view depth, > 0 on every hit */
  }
  vec4 clip = u_view_proj * vec4(texelFetch(u_position, px, 0).xyz, 1.0);
  gl_FragDepth = clamp(clip.z / clip.w * 0.5 + 0.5, 0.0, 1.0);

  vec3 rgb = vec3(0.5);
  ivec2 cell = px / max(u_block, 1);
  vec4 block = texelFetch(u_intervals, cell, 0);
  if (u_mode == DEBUG_STEPS) {
    float fetches = texelFetch(u_stats, px, 0).x;
    if (u_block > 0 && block.w > 0.5) {
      fetches += texelFetch(u_block_stats, cell, 0).x / float(u_block * u_block);
    }
    rgb = ramp(fetches / u_scale);
  }
  else if (u_mode == DEBUG_INTERVALS) {
    if (u_block > 0) {
      rgb = block.w > 0.5 ? ramp((block.x - block.y) / u_scale) : FLAGGED;
      /* Darken each block's first row and column: the grid itself is visible. */
      if (px.x % u_block == 0 || px.y % u_block == 0) {
        rgb *= 0.75;
      }
    }
  }
  else if (u_mode == DEBUG_DEPTH) {
    rgb = ramp((color.a - u_depth_range.x) / max(u_depth_range.y - u_depth_range.x, 1e-12));
  }
  else { /* DEBUG_ERROR */
    float e = texelFetch(u_error, px, 0).x;
    rgb = gave_up ? GAVE_UP : (e < 0.0 ? FLAGGED : ramp(e / u_scale));
  }
  out_color = vec4(rgb, 1.0);
}
