/* SPDX-License-Identifier: GPL-3.0-or-later */
/* Exact first intersection of a ray segment with one bilinear cell.
 * Along the ray the bilinear height is quadratic in t, so the crossing is the
 * first root of a quadratic: no sampling error, only float rounding.  The
 * reference in core/reference.py solves the same equation in float64. */

/* A step, in cells, that moves a point at cell coordinate `pc` off a cell
 * boundary whatever its magnitude: 1e-4 cell, or a few float32 ulps of
 * |pc| when that is more (far from the origin, a fixed nudge would round to
 * nothing and a traversal would stall on the boundary). */
vec2 boundary_nudge(vec2 pc)
{
  return max(vec2(1e-4), abs(pc) * 5e-7);
}

/* `c`: lower-left texel of the cell; the segment [ta, tb] must lie in it. */
bool patch_hit(ivec2 c, vec3 o, vec3 d, float ta, float tb, inout SearchStats st, out float t_hit)
{
  st.fetches += 1.0;
  ivec2 size = textureSize(u_height, 0);
  vec4 h = height_cell(c, size);
  vec3 p = o + ta * d;
  vec2 f0 = p.xy * vec2(size) - 0.5 - vec2(c);
  vec2 a = d.xy * vec2(size);
  float e = h.x - h.y - h.z + h.w;
  float h0 = mix(mix(h.x, h.y, f0.x), mix(h.z, h.w, f0.x), f0.y);
  float h1 = (h.y - h.x) * a.x + (h.z - h.x) * a.y + e * (f0.x * a.y + f0.y * a.x);
  float h2 = e * a.x * a.y;
  /* f(s) = z(s) - h(s) = C + B s + A s^2 on s in [0, L]. */
  float C = p.z - h0;
  float B = d.z - h1;
  float A = -h2;
  float L = max(tb - ta, 0.0);
  t_hit = ta;
  if (C <= 0.0) {
    return true;
  }
  float s = -1.0;
  if (abs(A) * L <= 1e-7 * (abs(B) + abs(C) / max(L, PD_TINY))) {
    if (B < 0.0) {
      s = -C / B;
    }
  }
  else {
    float disc = B * B - 4.0 * A * C;
    if (disc >= 0.0) {
      /* Stable roots: q = -(B + sign(B) sqrt(disc)) / 2, roots q / A and C / q. */
      float q = -0.5 * (B + (B >= 0.0 ? 1.0 : -1.0) * sqrt(disc));
      float r1 = q / A;
      float r2 = (q != 0.0) ? C / q : -1.0;
      float lo = min(r1, r2), hi = max(r1, r2);
      s = (lo >= 0.0) ? lo : hi;
    }
  }
  if (s >= 0.0 && s <= L) {
    t_hit = ta + s;
    return true;
  }
  /* Rounding can lose a root that touches the far end: the sign decides. */
  float f_end = C + L * (B + L * A);
  if (f_end <= 0.0) {
    t_hit = tb;
    return true;
  }
  return false;
}
