# SPDX-License-Identifier: GPL-3.0-or-later
"""The curved shell refuses, with a message, a mesh its face texture cannot hold."""

from __future__ import annotations

import numpy as np
import pytest
from pixel_displacement.core import curved_shell, meshes, patches


def test_too_many_faces_for_the_face_texture_is_a_clear_error(monkeypatch):
    mesh = patches.patch_mesh(meshes.uv_sphere(8, 4), np.eye(4))
    # 32 faces against a texture of one row of 16: the same check as a 1M-face mesh against the real limit.
    monkeypatch.setattr(curved_shell, "FACES_PER_ROW", 16)
    monkeypatch.setattr(curved_shell, "MAX_FACE_ROWS", 1)
    with pytest.raises(ValueError, match="at most 16 faces per object"):
        curved_shell.build_curved_shell(mesh, -0.05, 0.05, (64, 64))
