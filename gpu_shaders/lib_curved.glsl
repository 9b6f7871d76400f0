/* SPDX-License-Identifier: GPL-3.0-or-later */
/* Blender's displaced surface over one face, the GPU twin of core/patches.py:
 * S(s, t) = P(s, t) + n(s, t) d with barycentric triangles, bilinear quads and
 * n the normalised interpolated corner normal, in displacement space (object
 * space when locked to the object's scale).  The face data layout is
 * core/curved_shell.py's (CURVED_FACE_TEXELS texels per face). */

/* CURVED_FACE_TEXELS, CURVED_FACES_PER_ROW: defined by the assembler from core/curved_shell.py. */
#define PATCH_QUAD 4
/* Newton steps per chord point: from the neighbouring point's (s, t, d) the
 * iteration is quadratic, and 3 steps reach float32 round-off on every face
 * the chord constant admits; the first point starts from the flat guess. */
#define NEWTON_STEPS 2
#define NEWTON_STEPS_FIRST 4
/* A point belongs to a face if its (s, t) is inside the domain within this
 * margin: neighbouring faces overlap by a hair instead of leaving a crack
 * (their chords approximate the same ray slightly differently). */
#define DOMAIN_MARGIN 1e-4

struct FacePatch {
  vec3 p[4];
  vec3 n[4];
  vec2 uv[4];
  int kind;
  float chord_constant; /* chords per unit of ray length: sqrt of the face's chord deviation constant */
  int open_edges;       /* bit k: edge k has no neighbouring face */
  int seam_edges;       /* bit k: edge k's neighbour has other UVs there (a UV seam) */
  vec4 planes[6];       /* conservative bounding planes (m, offset): m . x <= offset inside */
  vec4 neighbours;      /* the face across edge k (-1: none) */
};

/* A face from its CURVED_FACE_TEXELS texels, in core/curved_shell.py's layout. */
FacePatch unpack_face(vec4 texels[CURVED_FACE_TEXELS])
{
  FacePatch f;
  for (int k = 0; k < 4; ++k) {
    vec4 a = texels[k];
    vec4 b = texels[4 + k];
    f.p[k] = a.xyz;
    f.n[k] = b.xyz;
    f.uv[k] = vec2(a.w, b.w);
  }
  vec4 info = texels[8];
  f.kind = int(info.x + 0.5);
  f.chord_constant = info.y;
  f.open_edges = int(info.z + 0.5);
  f.seam_edges = int(info.w + 0.5);
  for (int j = 0; j < 6; ++j) {
    f.planes[j] = texels[9 + j];
  }
  f.neighbours = texels[15];
  return f;
}

/* Any face, read from the face texture (a neighbour's; the fragment's own face comes from its flat
 * inputs, read once per vertex by curved_vert.glsl). */
FacePatch load_face(int face)
{
  ivec2 base = face_texel_origin(face);
  vec4 texels[CURVED_FACE_TEXELS];
  for (int k = 0; k < CURVED_FACE_TEXELS; ++k) {
    texels[k] = texelFetch(u_faces, base + ivec2(k, 0), 0);
  }
  return unpack_face(texels);
}

void patch_weights(int kind, vec2 st, out vec4 w, out vec4 ws, out vec4 wt)
{
  float s = st.x, t = st.y;
  if (kind == PATCH_QUAD) {
    w = vec4((1.0 - s) * (1.0 - t), s * (1.0 - t), s * t, (1.0 - s) * t);
    ws = vec4(t - 1.0, 1.0 - t, t, -t);
    wt = vec4(s - 1.0, -s, s, 1.0 - s);
  }
  else {
    w = vec4(1.0 - s - t, s, t, 0.0);
    ws = vec4(-1.0, 1.0, 0.0, 0.0);
    wt = vec4(-1.0, 0.0, 1.0, 0.0);
  }
}

vec3 mix4(vec4 w, vec3 a[4])
{
  return w.x * a[0] + w.y * a[1] + w.z * a[2] + w.w * a[3];
}

vec2 mix4(vec4 w, vec2 a[4])
{
  return w.x * a[0] + w.y * a[1] + w.z * a[2] + w.w * a[3];
}

struct PatchPoint {
  vec3 p, n, dp_s, dp_t, dn_s, dn_t;
  vec2 uv, duv_s, duv_t;
};

PatchPoint patch_eval(FacePatch f, vec2 st)
{
  vec4 w, ws, wt;
  patch_weights(f.kind, st, w, ws, wt);
  PatchPoint q;
  vec3 N = mix4(w, f.n);
  float len = max(length(N), PD_TINY);
  q.n = N / len;
  vec3 dN_s = mix4(ws, f.n), dN_t = mix4(wt, f.n);
  q.dn_s = (dN_s - q.n * dot(q.n, dN_s)) / len;
  q.dn_t = (dN_t - q.n * dot(q.n, dN_t)) / len;
  q.p = mix4(w, f.p);
  q.dp_s = mix4(ws, f.p);
  q.dp_t = mix4(wt, f.p);
  q.uv = mix4(w, f.uv);
  q.duv_s = mix4(ws, f.uv);
  q.duv_t = mix4(wt, f.uv);
  return q;
}

/* (s, t, d) of x in the face's flat approximation (corner 0, two edges, mean normal). */
vec3 patch_affine_guess(FacePatch f, vec3 x)
{
  bool quad = f.kind == PATCH_QUAD;
  vec3 e_t = (quad ? f.p[3] : f.p[2]) - f.p[0];
  vec3 nbar = normalize(f.n[0] + f.n[1] + f.n[2] + (quad ? f.n[3] : f.n[2]));
  return inverse(mat3(f.p[1] - f.p[0], e_t, nbar)) * (x - f.p[0]);
}

/* Newton on S(s, t) + n(s, t) d = x, from and into `std`; returns the residual |x - S| its last step
 * started from (converging, the result is far closer still). */
float patch_invert(FacePatch f, vec3 x, inout vec3 std, int steps)
{
  float residual = 0.0;
  for (int i = 0; i < steps; ++i) {
    PatchPoint q = patch_eval(f, std.xy);
    vec3 r = x - (q.p + q.n * std.z);
    mat3 J = mat3(q.dp_s + q.dn_s * std.z, q.dp_t + q.dn_t * std.z, q.n);
    std += inverse(J) * r;
    residual = length(r);
  }
  return residual;
}

/* A chord point whose Newton's last step started this far from x (in shell thicknesses) has not converged:
 * far outside a strongly bent face (smooth normals across a crease) the map (s, t, d) -> S folds, and the
 * iteration can stop on (s, t) inside the domain for a point that lies far outside the face.  Converging,
 * the last step starts within ~1e-4 of a thickness; a fold leaves it at a sizeable fraction of the face. */
#define NEWTON_RESIDUAL_MAX 0.01

/* x's (s, t, d) in the face from the warm start `std`, or from the flat guess where that does not converge;
 * false where neither converges (the point is then outside the face's volume). */
bool patch_locate(FacePatch f, vec3 x, inout vec3 std, int steps)
{
  float tol = NEWTON_RESIDUAL_MAX * (u_d_range.y - u_d_range.x);
  if (patch_invert(f, x, std, steps) <= tol) {
    return true;
  }
  std = patch_affine_guess(f, x);
  return patch_invert(f, x, std, NEWTON_STEPS_FIRST) <= tol;
}

/* Texture space (u, v, z) of a face point (s, t, d). */
vec3 patch_tex(FacePatch f, vec3 std)
{
  vec4 w, ws, wt;
  patch_weights(f.kind, std.xy, w, ws, wt);
  return vec3(mix4(w, f.uv), (std.z - u_d_range.x) / (u_d_range.y - u_d_range.x));
}

/* The ray's interval inside the face's bounding polytope (slab test). */
bool face_interval(FacePatch f, vec3 o, vec3 d, out float t_in, out float t_out)
{
  t_in = -3.0e38;
  t_out = 3.0e38;
  for (int j = 0; j < 6; ++j) {
    float num = f.planes[j].w - dot(f.planes[j].xyz, o);
    float den = dot(f.planes[j].xyz, d);
    if (den == 0.0) {
      if (num < 0.0) {
        return false;
      }
    }
    else if (den < 0.0) {
      t_in = max(t_in, num / den);
    }
    else {
      t_out = min(t_out, num / den);
    }
  }
  return t_in <= t_out;
}

/* Clip [lo, hi] of a chord parameter by g(a) = g0 + a (g1 - g0) >= 0;
 * `entry` becomes `side` where this constraint is the one the chord enters by. */
void clip_linear(float g0, float g1, int side, inout float lo, inout float hi, inout int entry)
{
  if (g0 >= 0.0 && g1 >= 0.0) {
    return;
  }
  if (g0 < 0.0 && g1 < 0.0) {
    hi = -1.0;
    return;
  }
  float a = g0 / (g0 - g1);
  if (g0 < 0.0) {
    if (a > lo) {
      lo = a;
      entry = side;
    }
  }
  else {
    hi = min(hi, a);
  }
}

/* Where a chord enters the face's volume: ENTRY_START (it starts inside),
 * an edge 0-3 (edge k runs from corner k to k + 1), the floor or the cap. */
#define ENTRY_START -1
#define ENTRY_FLOOR 4
#define ENTRY_CAP 5

/* The part [lo, hi] of the chord between face points a and b (their (s, t) and
 * texture z) that lies in the face's domain and in 0 <= z <= 1; lo > hi if none.
 * `entry`: the side it enters by. */
vec2 chord_in_domain(int kind, vec2 sa, vec2 sb, float za, float zb, out int entry)
{
  float lo = 0.0, hi = 1.0;
  entry = ENTRY_START;
  if (kind == PATCH_QUAD) {
    clip_linear(sa.y + DOMAIN_MARGIN, sb.y + DOMAIN_MARGIN, 0, lo, hi, entry);             /* t = 0 */
    clip_linear(1.0 + DOMAIN_MARGIN - sa.x, 1.0 + DOMAIN_MARGIN - sb.x, 1, lo, hi, entry); /* s = 1 */
    clip_linear(1.0 + DOMAIN_MARGIN - sa.y, 1.0 + DOMAIN_MARGIN - sb.y, 2, lo, hi, entry); /* t = 1 */
    clip_linear(sa.x + DOMAIN_MARGIN, sb.x + DOMAIN_MARGIN, 3, lo, hi, entry);             /* s = 0 */
  }
  else {
    clip_linear(sa.y + DOMAIN_MARGIN, sb.y + DOMAIN_MARGIN, 0, lo, hi, entry); /* corners 0-1 */
    clip_linear(1.0 + DOMAIN_MARGIN - sa.x - sa.y, 1.0 + DOMAIN_MARGIN - sb.x - sb.y, 1, lo, hi, entry);
    clip_linear(sa.x + DOMAIN_MARGIN, sb.x + DOMAIN_MARGIN, 2, lo, hi, entry); /* corners 2-0 */
  }
  clip_linear(za, zb, ENTRY_FLOOR, lo, hi, entry);
  clip_linear(1.0 - za, 1.0 - zb, ENTRY_CAP, lo, hi, entry);
  return vec2(lo, hi);
}

/* Whether a face point (s, t, z) lies in the face's volume: its domain (with the margin) and 0 <= z <= 1. */
bool in_face_volume(int kind, vec2 st, float z)
{
  bool in_domain = kind == PATCH_QUAD ?
                       all(greaterThanEqual(st, vec2(-DOMAIN_MARGIN))) &&
                           all(lessThanEqual(st, vec2(1.0 + DOMAIN_MARGIN))) :
                       min(st.x, st.y) >= -DOMAIN_MARGIN && st.x + st.y <= 1.0 + DOMAIN_MARGIN;
  return in_domain && z >= 0.0 && z <= 1.0;
}

/* Normal of the displaced surface at a face point, displacement space: the
 * cross product of S's partial derivatives, the height's gradient included
 * (so smooth meshes shade smooth and the relief shades as it is). */
vec3 displaced_normal(FacePatch f, vec2 st, float z, vec2 height_grad)
{
  PatchPoint q = patch_eval(f, st);
  float thickness = u_d_range.y - u_d_range.x;
  float D = u_d_range.x + thickness * z;
  vec3 S_s = q.dp_s + q.dn_s * D + q.n * (thickness * dot(height_grad, q.duv_s));
  vec3 S_t = q.dp_t + q.dn_t * D + q.n * (thickness * dot(height_grad, q.duv_t));
  vec3 nn = cross(S_s, S_t);
  float len = length(nn);
  nn = len > 0.0 ? nn / len : q.n;
  return dot(nn, q.n) < 0.0 ? -nn : nn;
}

/* A displacement-space direction in texture space at a face point (the local
 * inverse of (s, t, d) -> S, then (s, t) -> uv): for the shadow ray. */
vec3 tex_direction(FacePatch f, vec3 std, vec3 v)
{
  PatchPoint q = patch_eval(f, std.xy);
  mat3 J = mat3(q.dp_s + q.dn_s * std.z, q.dp_t + q.dn_t * std.z, q.n);
  vec3 l = inverse(J) * v;
  return vec3(l.x * q.duv_s + l.y * q.duv_t, l.z / (u_d_range.y - u_d_range.x));
}
