/* SPDX-License-Identifier: GPL-3.0-or-later */
/* Where a curved face's CURVED_FACE_TEXELS texels start in the face texture (core/curved_shell.py's
 * layout, CURVED_FACES_PER_ROW faces per row): read by both stages of the curved march. */
ivec2 face_texel_origin(int face)
{
  return ivec2((face % CURVED_FACES_PER_ROW) * CURVED_FACE_TEXELS, face / CURVED_FACES_PER_ROW);
}
