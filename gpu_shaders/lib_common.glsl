/* SPDX-License-Identifier: GPL-3.0-or-later */
/* Shared by every pass: flags, the per-pixel cost counters and camera rays.
 * The interface (push constants, samplers, vertex inputs) is declared in
 * render/shaders.py next to these files, the way Blender's create-infos do. */

/* ---- Configuration ----------------------------------------------------
 * The bits of u_flags (FLAG_*), the wrap codes (WRAP_*) and the sentinels
 * PD_TINY (the smallest divisor) and PD_HUGE ("never") are #defines generated
 * from gpu_shaders/interface.py, where each is declared once with its meaning. */

bool flag_set(int bit)
{
  return (u_flags & bit) != 0;
}

/* Hardware-independent cost: one `fetch` is one bilinear height sample (or
 * one pyramid/cone/distance read), one `iteration` one trip round a loop.
 * `budget_ends`: walks that ran out of iterations before their range ended;
 * such a walk reports a miss, never a hit, and the pixel is marked
 * (MARK_BUDGET_END, gpu_shaders/interface.PIXEL_MARKS). */
struct SearchStats {
  float fetches;
  float iterations;
  float budget_ends;
};

/* World-space ray through a full-resolution pixel position (pixel centres at
 * .5), for perspective and orthographic cameras alike.  The view's rays are
 * affine in the pixel: origin and direction are formed per view and surface
 * in float64 on the CPU (core/camera.ray_setup: the eye or the pixel's point
 * on the near plane, moved along the ray to just in front of the surface
 * drawn, so the origin is near it) and evaluated here relative to the target's
 * centre, with no cancellation: nothing is unprojected, so the rays hold at
 * any clip range.  The origin lies on the pixel's ray, at or past the near
 * plane and in front of everything this draw's surface shows; the direction
 * has unit view depth. */
void camera_ray(vec2 pixel, out vec3 origin, out vec3 direction)
{
  vec2 q = pixel - 0.5 * u_target.xy; /* exact: half-integers minus halves */
  origin = u_ray[0].xyz + q.x * u_ray[1].xyz + q.y * u_ray[2].xyz;
  direction = u_ray[3].xyz + q.x * u_ray[4].xyz + q.y * u_ray[5].xyz;
}

/* Rays start on the near plane: camera_ray's origins were moved forward, by
 * u_ray[0].w of view depth, past empty space only.  For a direction `d` as
 * camera_ray gives it (unit view depth, mapped into any affine frame), the
 * ray's point on the near plane is o - u_ray[0].w * d. */
vec3 near_point(vec3 o, vec3 d)
{
  return o - u_ray[0].w * d;
}

/* Flat per-triangle maps, rows of 3x4 affine matrices (core/shell.py). */
vec3 affine_point(vec4 r0, vec4 r1, vec4 r2, vec3 p)
{
  vec4 h = vec4(p, 1.0);
  return vec3(dot(r0, h), dot(r1, h), dot(r2, h));
}

vec3 affine_vector(vec4 r0, vec4 r1, vec4 r2, vec3 v)
{
  return vec3(dot(r0.xyz, v), dot(r1.xyz, v), dot(r2.xyz, v));
}

/* A texture-space ray ready to search: p(t) = o + t * d, with d.z = -1 when
 * it descends (so t is the height it has dropped), started at the shell's top
 * (or at the camera when the camera is inside the shell) and ending where it
 * reaches the shell floor z = 0, which is always a hit because h >= 0, or
 * where it leaves the UV domain when silhouettes are on. */
struct TexRay {
  vec3 o;
  vec3 d;
  float t_end;     /* end of the search */
  bool descending; /* false: horizontal or upward (camera in the shell) */
  bool floor_end;  /* p(t_end) is on the shell floor, so it is under the surface */
};

/* Flipping the tangent or bitangent mirrors the ray's motion across the
 * surface about the point where it enters the shell, as a mirrored tangent
 * frame would; the entry point itself stays where the geometry puts it. */
vec3 flip_direction(vec3 d)
{
  if (flag_set(FLAG_FLIP_U)) {
    d.x = -d.x;
  }
  if (flag_set(FLAG_FLIP_V)) {
    d.y = -d.y;
  }
  return d;
}

bool make_tex_ray(vec3 o, vec3 d, out TexRay r)
{
  float horizontal = length(d.xy);
  /* A ray within 1e-6 rad of horizontal never reaches the floor inside any
   * finite domain in float precision; it is searched as an upward ray. */
  r.descending = d.z < -1e-6 * horizontal;
  if (r.descending) {
    /* Re-origin at the top of the shell, or at the near plane when that is
     * later: the ray's entry point, where the flips mirror it. */
    float t_near = u_ray[0].w * d.z; /* <= 0: the near plane, in units of d.z = -1 */
    d /= -d.z;
    float t_top = max(o.z - 1.0, t_near);
    o += t_top * d;
    r.t_end = max(o.z, 0.0);
  }
  else {
    d /= max(length(d), PD_TINY);
    if (o.z > 1.0) {
      return false; /* above the shell and not coming down */
    }
    r.t_end = d.z > 0.0 ? (1.0 - o.z) / d.z : 4.0;
  }
  d = flip_direction(d);
  r.floor_end = r.descending;
  /* Clip against the UV domain (a rectangle, so once out the ray never returns). */
  if (flag_set(FLAG_SILHOUETTES)) {
    vec2 inv = 1.0 / vec2(abs(d.x) > PD_TINY ? d.x : PD_TINY, abs(d.y) > PD_TINY ? d.y : PD_TINY);
    vec2 t0 = (u_uv_domain.xy - o.xy) * inv;
    vec2 t1 = (u_uv_domain.zw - o.xy) * inv;
    vec2 tmin = min(t0, t1), tmax = max(t0, t1);
    float t_in = max(tmin.x, tmin.y);
    float t_out = min(tmax.x, tmax.y);
    if (t_out < max(t_in, 0.0)) {
      return false;
    }
    if (t_in > 0.0) {
      /* Entering the domain later (through a wall): start there. */
      o += t_in * d;
      r.t_end -= t_in;
      t_out -= t_in;
    }
    if (t_out < r.t_end) {
      r.t_end = t_out;
      r.floor_end = false;
    }
  }
  r.o = o;
  r.d = d;
  return r.t_end >= 0.0;
}

/* Number of linear steps over [t0, t1]: fixed, or one step per 1 / density
 * texels of travel when the quality follows the view (core/step_policy.py
 * derives the density from the error target). */
int linear_steps(vec3 d, float t0, float t1)
{
  if (!flag_set(FLAG_AUTO_STEPS)) {
#ifdef PD_STEPS_PER_HEIGHT
    /* The curved march searches chords, each a part of the ray's drop through
     * the shell (t is height dropped, d.z = -1): u_steps over the whole height,
     * as the flat march spends them, not u_steps per chord. */
    return max(int(ceil(float(u_steps) * max(t1 - t0, 0.0))), 1);
#else
    return max(u_steps, 1);
#endif
  }
  vec2 travel = abs(d.xy) * max(t1 - t0, 0.0) * vec2(textureSize(u_height, 0));
  float texels = max(travel.x, travel.y);
  return clamp(int(ceil(texels * u_step_density)), 1, max(u_steps, 1));
}
