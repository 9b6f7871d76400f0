/* SPDX-License-Identifier: GPL-3.0-or-later */
/* Face polytopes of the curved march (core/curved_shell.py): world positions
 * and the face each vertex belongs to; clipped by lib_clip_vert.glsl. */
void main()
{
  v_face = face_id;
  gl_Position = u_view_proj * vec4(pos, 1.0);
#ifdef PD_CLIP
  write_clip_distances(pos);
#endif
}
