/* SPDX-License-Identifier: GPL-3.0-or-later */
/* Pass 1 of the screen-space depth interval grid (after Judnich & Ling
 * 2013), one fragment per u_block x u_block block of final pixels.
 *
 * Output: (z_near, z_far, map id, valid): every pixel of the block whose ray
 * uses the same texture-space map has its first hit at a height in
 * [z_far, z_near].  Why it holds (PD_BOUNDS_PYRAMID):
 *  - The block's pixel rays are a projective family of lines: in texture
 *    space every pixel ray at height z passes inside the convex hull of the
 *    four corner rays at that height (the corner pixels' centres bound the
 *    block's).
 *  - Between heights z_lo < z_hi the beam lies inside the bounding box of the
 *    eight corner points; if the pyramid's max over that box is below z_lo,
 *    no pixel ray meets the surface in the slab; a ray cannot meet it above
 *    the max either.  So the first hit is at or below z_near.
 *  - At height z, if the pyramid's min over the beam's section is >= z, every
 *    pixel ray is at or under the surface there: the first hit is at or above
 *    that z_far.
 * Pyramid cells bound bilinear patches (their four corner texels), so the
 * bounds include filtering.  Blocks the construction cannot bound (a corner
 * ray that does not descend) are flagged invalid and pass 2 searches fully.
 *
 * PD_BOUNDS_NONE is the paper's setting without preprocessing: one ordinary
 * ray (linear + secant search) per block corner, the interval spanning their
 * hits plus one linear step.  Not conservative: tests report how often it
 * misses. */

#define BOUND_REFINEMENTS 3 /* halvings of the last step of the lower bound */

vec2 beam_point(vec3 o, vec3 d, float z)
{
  return o.xy + (o.z - z) * d.xy;
}

/* Bounding box of the four corner rays between heights za and zb. */
vec2 beam_box_min(vec3 o[4], vec3 d[4], float za, float zb)
{
  vec2 m = vec2(PD_HUGE);
  for (int i = 0; i < 4; ++i) {
    m = min(m, min(beam_point(o[i], d[i], za), beam_point(o[i], d[i], zb)));
  }
  return m;
}

vec2 beam_box_max(vec3 o[4], vec3 d[4], float za, float zb)
{
  vec2 m = vec2(-PD_HUGE);
  for (int i = 0; i < 4; ++i) {
    m = max(m, max(beam_point(o[i], d[i], za), beam_point(o[i], d[i], zb)));
  }
  return m;
}

#ifdef PD_BOUNDS_PYRAMID
/* True when every pixel ray of the block is at or under the surface at z. */
bool beam_under(vec3 o[4], vec3 d[4], float z, vec2 eps, int nodes, inout SearchStats st)
{
  vec2 mm = pyramid_range_n(beam_box_min(o, d, z, z) - eps, beam_box_max(o, d, z, z) + eps, nodes, st);
  return mm.x >= z;
}
#endif

void main()
{
  SearchStats st = SearchStats(0.0, 0.0, 0.0);
  ivec2 b = ivec2(gl_FragCoord.xy);
  vec2 lo_px = vec2(b * u_block) + 0.5;
  vec2 hi_px = min(vec2((b + 1) * u_block), u_target.xy) - 0.5;
  vec2 px[4] = vec2[4](lo_px, vec2(hi_px.x, lo_px.y), vec2(lo_px.x, hi_px.y), hi_px);
  vec3 o[4];
  vec3 d[4];
  float z_top = 0.0;
  vec2 size = vec2(textureSize(u_height, 0));
  float per_z = 0.0; /* texels travelled per unit of height */
  for (int i = 0; i < 4; ++i) {
    vec3 ow, dw;
    camera_ray(px[i], ow, dw);
    /* The corner's whole line bounds the beam, even where it lies outside
     * the UV domain; only a corner that does not descend is fatal. */
    vec3 dd = affine_vector(v_tex0, v_tex1, v_tex2, dw);
    if (!(dd.z < -1e-6 * length(dd.xy))) {
      out_interval = vec4(1.0, 0.0, v_tri, 0.0);
      out_block_stats = vec4(st.fetches, st.iterations, 0.0, 0.0);
      return;
    }
    vec3 oo = affine_point(v_tex0, v_tex1, v_tex2, ow);
    if (i == 0 && redundant_floor_fragment(near_point(oo, dd))) {
      discard;
    }
    float t_near = u_ray[0].w * dd.z;
    dd /= -dd.z;
    /* As make_tex_ray: from the shell top (or the near plane) on, with the flips applied there. */
    o[i] = oo + max(oo.z - 1.0, t_near) * dd;
    d[i] = flip_direction(dd);
    z_top = max(z_top, min(o[i].z, 1.0));
    per_z = max(per_z, max(abs(d[i].x) * size.x, abs(d[i].y) * size.y));
  }
  /* A repeating image: work in the tile of the first corner (one shift for
   * all four keeps the beam intact), so float32 keeps its precision. */
  if (u_wrap == WRAP_REPEAT) {
    vec2 tile = floor(o[0].xy);
    for (int i = 0; i < 4; ++i) {
      o[i].xy -= tile;
    }
  }
  /* Float slack on the beam's boxes: far below one texel, far above rounding. */
  vec2 eps = 1e-3 / size;

#ifdef PD_BOUNDS_PYRAMID
  /* Upper bound: a max-mip traversal of the beam.  A slab is as thick as
   * the beam needs to travel one node of the current level; an empty slab is
   * skipped and the next one is taken a level coarser, a slab that may hold
   * surface is cut to its max and retried a level finer.  At level 0 (one
   * cell of travel) the slab's max is the bound. */
  int top = pyramid_top_level();
  float z_near = z_top;
  float inv_per_z = 1.0 / max(per_z, 1e-6);
  /* Start at the level whose nodes match the beam's whole travel through the
   * shell: coarser levels would only be descended again. */
  int level = clamp(int(ceil(log2(max(per_z * z_top, 1.0)))), 0, top);
  for (int k = 0; k < u_max_slabs && z_near > 0.0; ++k) {
    st.iterations += 1.0;
    float z_lo = max(z_near - exp2(float(level)) * inv_per_z, 0.0);
    vec2 mm = pyramid_range(beam_box_min(o, d, z_near, z_lo) - eps, beam_box_max(o, d, z_near, z_lo) + eps, st);
    if (mm.y < z_lo) {
      z_near = z_lo; /* nothing in this slab for any pixel */
      level = min(level + 1, top);
      continue;
    }
    z_near = min(z_near, mm.y); /* nothing above the slab's max */
    if (level == 0) {
      break;
    }
    level -= 1;
  }

  /* Lower bound: the highest height found, below z_near, where the whole
   * beam section is under the surface: steps doubling from one cell of
   * travel, then halving back between the last two heights tried.  Exact
   * inner walks stop at the hit and never need it (PD_NO_FAR_BOUND): z_far
   * stays at the floor, which is trivially a bound. */
  float z_far = 0.0;
#ifdef PD_NO_FAR_BOUND
  if (false) {
  }
#else
  if (beam_under(o, d, z_near, eps, 2, st)) {
    z_far = z_near;
  }
  else {
    float z_above = z_near;
    float step = inv_per_z;
    for (int k = 0; k < u_max_slabs; ++k) {
      st.iterations += 1.0;
      float z = max(z_near - step, 0.0);
      if (z <= 0.0 || beam_under(o, d, z, eps, 2, st)) {
        z_far = z;
        break;
      }
      z_above = z;
      step *= 2.0;
    }
    for (int k = 0; k < BOUND_REFINEMENTS && z_above > z_far; ++k) {
      st.iterations += 1.0;
      float z_mid = 0.5 * (z_far + z_above);
      if (beam_under(o, d, z_mid, eps, 2, st)) {
        z_far = z_mid;
      }
      else {
        z_above = z_mid;
      }
    }
  }
#endif
#else /* PD_BOUNDS_NONE */
  float z_near = 0.0, z_far = 1.0;
  for (int i = 0; i < 4; ++i) {
    vec3 oi = o[i];
    bool hit;
    float t = search_secant(oi, d[i], 0.0, max(oi.z, 0.0), true, st, hit);
    float zi = oi.z - t;
    z_near = max(z_near, zi);
    z_far = min(z_far, zi);
  }
  float margin = z_top / float(max(u_steps, 1));
  z_near = min(z_near + margin, z_top);
  z_far = max(z_far - margin, 0.0);
#endif
  out_interval = vec4(z_near, z_far, v_tri, 1.0);
  out_block_stats = vec4(st.fetches, st.iterations, z_near - z_far, 0.0);
}
