# SPDX-License-Identifier: GPL-3.0-or-later
"""Scene reading: Blender data in, plain numpy records (core/records.Surface) out.

This is the only module that walks materials, node trees, images and meshes.
It never changes them.  Every problem becomes a :class:`Problem` with a
message an artist can act on (shown in the panel, the operator report and the
command line), never an exception.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import bpy
import numpy as np

from ..core import heightfield
from ..core.log import ERROR, Log
from ..core.records import Problem, Surface, View
from ..core.shell import MeshArrays
from ..core.surfaces import build_surface

SUPPORTED_EXTENSIONS = {"REPEAT": "REPEAT", "EXTEND": "EXTEND", "CLIP": "CLIP"}


@dataclass
class HeightSource:
    """Where a material's displacement comes from, as read (nothing is changed)."""

    image: bpy.types.Image | None = None
    uv_map: str = ""
    midlevel: float = 0.5
    scale: float = 0.1
    wrap: str = "REPEAT"
    use_alpha: bool = False
    object_space: bool = True  # Displacement node space: OBJECT (scales with the object) or WORLD
    albedo_image: bpy.types.Image | None = None
    problems: list[Problem] = field(default_factory=list)

    @property
    def ok(self) -> bool:
        return self.image is not None and not any(p.severity == "ERROR" for p in self.problems)


def _linked_node(socket):
    if socket is None or not socket.is_linked:
        return None, None
    link = socket.links[0]
    node = link.from_node
    # Reroutes are transparent: one fed by nothing is nothing connected.
    while node.type == "REROUTE":
        if not node.inputs[0].is_linked:
            return None, None
        link = node.inputs[0].links[0]
        node = link.from_node
    return node, link.from_socket


def _output_node(tree):
    outputs = [n for n in tree.nodes if n.type == "OUTPUT_MATERIAL"]
    for node in outputs:
        if getattr(node, "is_active_output", False) and node.target in {"ALL", "CYCLES"}:
            return node
    return outputs[0] if outputs else None


@dataclass(frozen=True)
class DisplacementChain:
    """The nodes from a material's output to its height, as linked (reroutes are skipped).

    Each field is None from the first missing link on; ``height_node`` is only
    looked for when ``displacement`` is a Displacement node."""

    tree: bpy.types.NodeTree | None = None
    output: bpy.types.Node | None = None  # the active Material Output (Cycles or All)
    displacement: bpy.types.Node | None = None  # what feeds its Displacement input, whatever its type
    height_node: bpy.types.Node | None = None  # what feeds the Displacement node's Height
    height_socket: bpy.types.NodeSocket | None = None  # the output socket of that link

    @property
    def from_displacement_node(self) -> bool:
        return self.displacement is not None and self.displacement.type == "DISPLACEMENT"


def displacement_chain(material: bpy.types.Material) -> DisplacementChain:
    """The one walk of the displacement node chain: scene reading, the panel and Bake Height use it."""
    tree = material.node_tree
    if tree is None:
        return DisplacementChain()
    out = _output_node(tree)
    if out is None:
        return DisplacementChain(tree)
    disp, _ = _linked_node(out.inputs.get("Displacement"))
    if disp is None or disp.type != "DISPLACEMENT":
        return DisplacementChain(tree, out, disp)
    node, socket = _linked_node(disp.inputs["Height"])
    return DisplacementChain(tree, out, disp, node, socket)


def _image_node_source(node, src: HeightSource, what: str) -> bpy.types.Image | None:
    if node.type != "TEX_IMAGE":
        return None
    if node.image is None:
        src.problems.append(Problem("ERROR", f"The Image Texture node feeding {what} has no image."))
        return None
    ext = SUPPORTED_EXTENSIONS.get(node.extension)
    if ext is None:
        src.problems.append(Problem("WARNING", f"Image extension '{node.extension}' is previewed as Repeat."))
        ext = "REPEAT"
    if what == "Height":
        src.wrap = ext
        if node.interpolation != "Linear":
            src.problems.append(
                Problem(
                    "WARNING",
                    f"The height image uses '{node.interpolation}' interpolation; the preview filters "
                    "bilinearly (Linear), as the comparisons do.",
                )
            )
        vec_node, vec_socket = _linked_node(node.inputs.get("Vector"))
        if vec_node is not None:
            if vec_node.type == "UVMAP":
                src.uv_map = vec_node.uv_map
            elif vec_node.type == "TEX_COORD" and vec_socket.name == "UV":
                src.uv_map = ""
            else:
                src.problems.append(
                    Problem(
                        "ERROR",
                        f"The height image's Vector input comes from '{vec_node.name}'; only a UV map "
                        "(UV Map node, Texture Coordinate UV, or nothing) can be previewed per pixel.",
                    )
                )
    return node.image


def _uses_nodes(material: bpy.types.Material) -> bool:
    """Whether the material's node tree is what renders: always from Blender 5.0 (where Material.use_nodes
    is deprecated, reading it warns, and it is to go in 6.0); Use Nodes on 4.5."""
    return bpy.app.version >= (5, 0, 0) or material.use_nodes


def read_height_source(material: bpy.types.Material) -> HeightSource:
    """Read the height source of a material per its Pixel Displacement settings."""
    settings = material.pixel_displacement
    src = HeightSource()
    tree = material.node_tree if _uses_nodes(material) else None
    if tree is not None:
        src.albedo_image = _albedo_image(tree)
    if settings.height_source == "IMAGE":
        src.image = settings.height_image
        src.uv_map = settings.uv_map
        src.midlevel = settings.midlevel
        src.scale = settings.scale
        if src.image is None:
            src.problems.append(Problem("ERROR", "Choose a height image in the panel."))
        return src
    if tree is None:
        src.problems.append(
            Problem("ERROR", "The material does not use nodes: no Displacement node to read.")
        )
        return src
    chain = displacement_chain(material)
    if chain.output is None:
        src.problems.append(Problem("ERROR", "The material has no Material Output node."))
        return src
    disp = chain.displacement
    if disp is None:
        src.problems.append(Problem("ERROR", "Nothing is connected to the Material Output's Displacement."))
        return src
    if disp.type != "DISPLACEMENT":
        src.problems.append(
            Problem(
                "ERROR",
                f"The Displacement input comes from '{disp.name}' ({disp.type.title()}), not a "
                "Displacement node. Use Bake Height to Image, or choose an image in the panel.",
            )
        )
        return src
    src.object_space = disp.space == "OBJECT"
    for name in ("Midlevel", "Scale"):
        if disp.inputs[name].is_linked:
            src.problems.append(
                Problem(
                    "ERROR", f"The Displacement node's {name} is connected; only a constant can be previewed."
                )
            )
    src.midlevel = float(disp.inputs["Midlevel"].default_value)
    src.scale = float(disp.inputs["Scale"].default_value)
    height_node, height_socket = chain.height_node, chain.height_socket
    if height_node is None:
        src.problems.append(Problem("ERROR", "The Displacement node's Height is not connected."))
        return src
    image = _image_node_source(height_node, src, "Height")
    if image is None and not src.problems:
        src.problems.append(
            Problem(
                "ERROR",
                f"Height comes from '{height_node.name}' ({height_node.bl_label}), a node setup the preview "
                "cannot evaluate per pixel. Use Bake Height to Image to turn it into an image.",
            )
        )
    src.image = image
    src.use_alpha = height_socket is not None and height_socket.name == "Alpha"
    return src


def _albedo_image(tree) -> bpy.types.Image | None:
    for node in tree.nodes:
        if node.type == "BSDF_PRINCIPLED":
            tex, _ = _linked_node(node.inputs.get("Base Color"))
            if tex is not None and tex.type == "TEX_IMAGE" and tex.image is not None and tex.image.has_data:
                return tex.image
    return None


def image_pixels(image: bpy.types.Image) -> tuple[np.ndarray | None, str]:
    """(H, W, 4) float32 pixels (row 0 at the bottom), or None with a message."""
    try:
        width, height = image.size
    except (ReferenceError, AttributeError):
        return None, "The height image was removed."
    if width == 0 or height == 0 or not image.has_data:
        where = image.filepath or "(no file path)"
        return None, f"Image '{image.name}' has no pixels: its file is missing or unreadable ({where})."
    pixels = np.empty(width * height * image.channels, dtype=np.float32)
    image.pixels.foreach_get(pixels)
    pixels = pixels.reshape(height, width, image.channels)
    if image.channels < 4:
        pad = np.ones((height, width, 4 - image.channels), dtype=np.float32)
        pixels = np.concatenate([pixels, pad], axis=2)
    return pixels, ""


def _srgb_to_linear(c: np.ndarray) -> np.ndarray:
    return np.where(c <= 0.04045, c / 12.92, ((c + 0.055) / 1.055) ** 2.4)


def read_height_field(
    src: HeightSource, invert: bool
) -> tuple[heightfield.HeightField | None, list[Problem]]:
    problems: list[Problem] = []
    pixels, message = image_pixels(src.image)
    if pixels is None:
        return None, [Problem("ERROR", message)]
    if (
        src.image.colorspace_settings.name
        not in {"Non-Color", "Linear", "Linear Rec.709", "Raw", "Generic Data"}
        and not src.image.is_float
    ):
        problems.append(
            Problem(
                "WARNING",
                f"Image '{src.image.name}' is in {src.image.colorspace_settings.name}; "
                "heights are decoded to linear as Cycles does. Set it to Non-Color for raw values.",
            )
        )
        pixels = pixels.copy()
        pixels[..., :3] = _srgb_to_linear(pixels[..., :3])
    raw = pixels[..., 3] if src.use_alpha else pixels[..., :3]
    field_ = heightfield.from_raw(raw, src.wrap, scale=src.scale, invert=invert)
    problems.extend(Problem("WARNING", w) for w in field_.warnings)
    if field_.flat or src.scale == 0.0:
        problems.append(
            Problem("WARNING", "The height image is flat or the scale is 0: nothing is displaced.")
        )
    return field_, problems


def mesh_arrays(
    mesh: bpy.types.Mesh, uv_map: str, material_index: int | None
) -> tuple[MeshArrays | None, str]:
    if len(mesh.polygons) == 0:
        return None, f"Mesh '{mesh.name}' has no faces."
    if uv_map:
        layer = mesh.uv_layers.get(uv_map)
    else:
        # Each layer's active_render flag exists in 4.5 and 5.x; the collection's shortcut only in 5.x.
        layer = next((lay for lay in mesh.uv_layers if lay.active_render), None) or mesh.uv_layers.active
    if layer is None:
        wanted = f"UV map '{uv_map}'" if uv_map else "UV map"
        return None, f"Mesh '{mesh.name}' has no {wanted}; per-pixel displacement needs UVs."
    mesh.calc_loop_triangles()
    n_v, n_l, n_t = len(mesh.vertices), len(mesh.loops), len(mesh.loop_triangles)

    def read(collection, name: str, count: int, dtype=np.float32) -> np.ndarray:
        # In Blender's own types (float32, int32) foreach_get copies the buffer at once; any other type is
        # converted item by item (~10x slower on a 32k-face mesh).  Widened after: the same values.
        out = np.empty(count, dtype=dtype)
        collection.foreach_get(name, out)
        return out.astype(np.float64 if dtype == np.float32 else np.int64)

    positions = read(mesh.vertices, "co", n_v * 3)
    loop_vertex = read(mesh.loops, "vertex_index", n_l, np.int32)
    uv = read(layer.data, "uv", n_l * 2)
    if hasattr(mesh, "corner_normals"):
        normals = read(mesh.corner_normals, "vector", n_l * 3)
    else:  # pragma: no cover - Blender < 4.1
        mesh.calc_normals_split()
        normals = read(mesh.loops, "normal", n_l * 3)
    if hasattr(mesh, "vertex_normals"):
        vertex_normals = read(mesh.vertex_normals, "vector", n_v * 3)
    else:  # pragma: no cover - Blender < 3.5
        vertex_normals = read(mesh.vertices, "normal", n_v * 3)
    tri_loops = read(mesh.loop_triangles, "loops", n_t * 3, np.int32).reshape(-1, 3)
    n_f = len(mesh.polygons)
    face_start = read(mesh.polygons, "loop_start", n_f, np.int32)
    face_total = read(mesh.polygons, "loop_total", n_f, np.int32)
    if material_index is not None and len(mesh.materials) > 1:
        mat_idx = read(mesh.loop_triangles, "material_index", n_t, np.int32)
        tri_loops = tri_loops[mat_idx == material_index]
        face_mat = read(mesh.polygons, "material_index", n_f, np.int32)
        face_start, face_total = (
            face_start[face_mat == material_index],
            face_total[face_mat == material_index],
        )
    return MeshArrays(
        positions.reshape(-1, 3),
        loop_vertex,
        uv.reshape(-1, 2),
        normals.reshape(-1, 3),
        tri_loops,
        face_start,
        face_total,
        vertex_normals.reshape(-1, 3),
    ), ""


@dataclass
class SceneRead:
    surfaces: list[Surface] = field(default_factory=list)
    problems: dict[str, list[Problem]] = field(default_factory=dict)  # "object / material" -> problems

    def log(self) -> Log:
        """Every problem as a log entry placed at its "object / material"."""
        out = Log()
        for where, ps in self.problems.items():
            out.extend(ps, where=where)
        return out

    def messages(self) -> list[str]:
        return self.log().texts()

    def errors(self) -> list[str]:
        return self.log().texts(ERROR)


# One bake's choice of materials (the command line's --materials / --enable-preview), by name:
# previewed or not, in place of their Enabled flag, so the choice never edits the user's materials.
_run_choice: dict[str, bool] = {}


def set_run_choice(choice: dict[str, bool]) -> None:
    """Treat these materials as enabled (True) or not (False) until clear_run_choice()."""
    _run_choice.clear()
    _run_choice.update(choice)


def clear_run_choice() -> None:
    _run_choice.clear()


def is_previewed(material: bpy.types.Material) -> bool:
    """The material's Enabled flag, unless a bake's run choice says otherwise."""
    return _run_choice.get(material.name, material.pixel_displacement.enabled)


def enabled_material_slots(obj: bpy.types.Object):
    for index, slot in enumerate(obj.material_slots):
        mat = slot.material
        if mat is not None and is_previewed(mat):
            yield index, mat


def read_surfaces(depsgraph, objects=None, *, require_enabled: bool = True) -> SceneRead:
    """Surfaces of every visible mesh object whose material has the preview enabled."""
    result = SceneRead()
    id_offset = 0
    candidates = objects if objects is not None else [o for o in depsgraph.scene.objects if o.visible_get()]
    for obj in candidates:
        if obj.type != "MESH":
            continue
        slots = (
            list(enabled_material_slots(obj))
            if require_enabled
            else list(enumerate(s.material for s in obj.material_slots if s.material is not None))
        )
        if not slots:
            continue
        obj_eval = obj.evaluated_get(depsgraph)
        mesh = obj_eval.data
        for index, mat in slots:
            where = f"{obj.name} / {mat.name}"
            settings = mat.pixel_displacement
            src = read_height_source(mat)
            problems = list(src.problems)
            surface = None
            if src.ok:
                field_, field_problems = read_height_field(src, settings.invert_height)
                problems.extend(field_problems)
                arrays, message = mesh_arrays(
                    mesh, src.uv_map, index if len(obj.material_slots) > 1 else None
                )
                if arrays is None:
                    problems.append(Problem("ERROR", message))
                elif field_ is not None:
                    surface, built_problems = make_surface(
                        where,
                        arrays,
                        np.array(obj_eval.matrix_world),
                        field_,
                        src,
                        lock_to_object_scale=src.object_space and settings.lock_to_object_scale,
                        id_offset=id_offset,
                    )
                    problems.extend(built_problems)
            if surface is not None:
                result.surfaces.append(surface)
                id_offset += surface.shell.map_count
            if problems:
                result.problems[where] = problems
    return result


def make_surface(
    name: str,
    arrays: MeshArrays,
    matrix_world: np.ndarray,
    field_: heightfield.HeightField,
    src: HeightSource,
    *,
    lock_to_object_scale: bool = True,
    id_offset: int = 0,
) -> tuple[Surface | None, list[Problem]]:
    """core.surfaces.build_surface with the height source's midlevel, scale and albedo image."""
    albedo = image_pixels(src.albedo_image)[0] if src.albedo_image is not None else None
    return build_surface(
        name,
        arrays,
        matrix_world,
        field_,
        midlevel=src.midlevel,
        scale=src.scale,
        lock_to_object_scale=lock_to_object_scale,
        id_offset=id_offset,
        albedo=albedo,
    )


def camera_view(depsgraph, camera_obj: bpy.types.Object, width: int, height: int) -> View:
    """The View of a camera object at a resolution (Blender's own projection, sensor fit included)."""
    cam_eval = camera_obj.evaluated_get(depsgraph)
    projection = np.array(cam_eval.calc_matrix_camera(depsgraph, x=width, y=height, scale_x=1.0, scale_y=1.0))
    view = np.array(cam_eval.matrix_world.inverted())
    return View(view, projection, width, height)


# ---- The material's own Displacement method (Material > Settings > Displacement) ---------------

# As Blender's UI names them (Material.displacement_method, 4.5 to 5.x).
DISPLACEMENT_METHOD_LABELS = {
    "BUMP": "Bump Only",
    "DISPLACEMENT": "Displacement Only",
    "BOTH": "Displacement and Bump",
}
FINAL_RENDER = {
    "BUMP": "Final render: bump only, no relief (shading only)",
    "DISPLACEMENT": "Final render: true displacement where the mesh is subdivided finely enough",
    "BOTH": "Final render: true displacement, bump for detail finer than the mesh",
}


def displacement_method(material: bpy.types.Material) -> str:
    """The material's Displacement method: Material.displacement_method (4.5 to 5.x), else Cycles' own."""
    for owner in (material, getattr(material, "cycles", None)):
        value = getattr(owner, "displacement_method", None)
        if value:
            return str(value)
    return "BUMP"  # Blender's default


def previews_as_bump(material: bpy.types.Material) -> bool:
    """Bump Only renders no relief, so the preview shows bump too unless the user asks for relief."""
    return displacement_method(material) == "BUMP" and not material.pixel_displacement.preview_displacement
