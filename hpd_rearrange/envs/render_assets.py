"""Render-only robot meshes: Fetch's URDF with simplified visual meshes, generated once into a cache.

On the CPU renderer (Mesa lavapipe) the cost of a depth frame grows with the triangle count, and
ManiSkill's Fetch draws ~128,000 triangles, almost all of the scene (the apartments are boxes).
`fetch_render_urdf("decimated", max_faces)` writes a copy of Fetch's URDF whose `<visual>` meshes
are quadric decimations (trimesh + fast-simplification) aiming at `max_faces` faces each (where the
decimation stalls, vertex clustering on 5 mm–2 cm grids comes first and the first result within
the budget, else the last, is kept: at 300, every mesh but the base's 522 faces is within it);
`<collision>` elements keep pointing at the original files, so physics is unchanged. The SRDF
(self-collision filter) is copied beside it under the same name: SAPIEN's URDF loader picks it up
by that name, and a Fetch without it drifts sideways when driving.

Modes: `full` (ManiSkill's own URDF, the reference), `decimated` (default), `collision` (the
collision meshes reused as visuals). Generation is deterministic; the result lives in
`$HPD_RENDER_CACHE` (default `~/.cache/hpd_rearrange/render_assets`) under a key that names the
mode, the face budget, the ManiSkill version and this module's format version, and is written into
a temporary folder that is renamed into place, so concurrent workers never see a half-written set.
"""

from __future__ import annotations

import hashlib
import os
import shutil
import tempfile
import xml.etree.ElementTree as ET
from importlib.metadata import version
from pathlib import Path

from ..fetch_model import fetch_urdf_path

RENDER_MESH_MODES = ("full", "decimated", "collision")
DEFAULT_MAX_FACES = 300
FORMAT_VERSION = 2  # bump when the generated files change for the same inputs


def cache_root() -> Path:
    env = os.environ.get("HPD_RENDER_CACHE")
    if env:
        return Path(env)
    base = os.environ.get("XDG_CACHE_HOME") or os.path.join(os.path.expanduser("~"), ".cache")
    return Path(base) / "hpd_rearrange" / "render_assets"


def _key(mode: str, max_faces: int) -> str:
    # The source path is in the key: the generated URDF points at its collision meshes by path.
    raw = f"fetch|{mode}|{max_faces}|{fetch_urdf_path()}|mani-skill={version('mani-skill')}|v{FORMAT_VERSION}"
    return f"fetch_{mode}_{max_faces}_{hashlib.sha256(raw.encode()).hexdigest()[:10]}"


CLUSTER_CELLS = (0.005, 0.01, 0.02)  # metres; vertex-clustering grids tried in turn (see _decimate)


def _cluster(mesh, cell: float):
    """Vertex clustering: weld all vertices in each `cell`-sized grid cube into their mean.

    Fetch's .dae meshes are made of dozens of open pieces; quadric decimation keeps their
    boundaries and stalls far above the budget (torso: 21,542 → 2,711 faces for a 300 target).
    Welding on a grid closes those seams at a bounded error (≤ the cell's diagonal).
    """
    import numpy as np
    import trimesh

    cells = np.floor(mesh.vertices / cell).astype(np.int64)
    _, inv = np.unique(cells, axis=0, return_inverse=True)
    inv = inv.ravel()
    counts = np.bincount(inv)
    verts = np.zeros((len(counts), 3))
    np.add.at(verts, inv, mesh.vertices)
    verts /= counts[:, None]
    faces = inv[mesh.faces]
    keep = (faces[:, 0] != faces[:, 1]) & (faces[:, 1] != faces[:, 2]) & (faces[:, 0] != faces[:, 2])
    faces = faces[keep]
    _, first = np.unique(np.sort(faces, axis=1), axis=0, return_index=True)
    return trimesh.Trimesh(verts, faces[np.sort(first)], process=False)


def _reduce(mesh, max_faces: int):
    if len(mesh.faces) <= max_faces:
        return mesh
    return mesh.simplify_quadric_decimation(face_count=max_faces)


def _decimate(src: Path, dst: Path, max_faces: int) -> int:
    import trimesh

    mesh = trimesh.load(str(src), force="mesh", process=False)
    # .dae files split vertices at texture seams; welding them first lets the decimation
    # collapse across seams instead of tearing the surface open.
    mesh.merge_vertices(merge_tex=True, merge_norm=True)
    mesh.remove_unreferenced_vertices()
    best = _reduce(mesh, max_faces)
    for cell in CLUSTER_CELLS:
        if len(best.faces) <= max_faces:
            break
        best = _reduce(_cluster(mesh, cell), max_faces)
    trimesh.Trimesh(best.vertices, best.faces, process=False).export(str(dst), file_type="obj",
                                                                      include_normals=False, include_texture=False)
    return int(len(best.faces))


def _visual_collision_pairs(root: ET.Element) -> dict[str, str]:
    """Per link: the collision mesh file of the link (for `collision` mode visuals)."""
    out = {}
    for link in root.iter("link"):
        col = link.find("collision/geometry/mesh")
        if col is not None:
            out[link.get("name")] = col.get("filename")
    return out


def _generate(out: Path, mode: str, max_faces: int) -> None:
    src_urdf = fetch_urdf_path()
    src_dir = src_urdf.parent
    tree = ET.parse(src_urdf)
    root = tree.getroot()
    collision_of = _visual_collision_pairs(root)
    (out / "meshes").mkdir(parents=True)
    done: dict[str, str] = {}
    for link in root.iter("link"):
        for vis in link.findall("visual"):
            mesh = vis.find("geometry/mesh")
            if mesh is None:
                continue
            name = mesh.get("filename")
            if mode == "collision" and link.get("name") in collision_of:
                name = collision_of[link.get("name")]
            if name not in done:
                rel = f"meshes/{Path(name).stem}.obj"
                _decimate(src_dir / name, out / rel, max_faces if mode == "decimated" else 10**9)
                done[name] = rel
            mesh.set("filename", done[name])
        for col in link.findall("collision/geometry/mesh"):
            col.set("filename", str((src_dir / col.get("filename")).resolve()))
    tree.write(out / src_urdf.name, encoding="unicode")
    srdf = src_urdf.with_suffix(".srdf")
    if srdf.exists():
        shutil.copyfile(srdf, out / srdf.name)


def fetch_render_urdf(mode: str = "decimated", max_faces: int = DEFAULT_MAX_FACES) -> str:
    """Path of a Fetch URDF whose visual meshes follow `mode` (see the module docstring)."""
    if mode not in RENDER_MESH_MODES:
        raise ValueError(f"render mesh mode must be one of {RENDER_MESH_MODES}, got {mode!r}")
    if mode == "full":
        return str(fetch_urdf_path())
    if mode == "decimated" and max_faces < 4:
        raise ValueError(f"max_faces must be at least 4, got {max_faces}")
    final = cache_root() / _key(mode, max_faces)
    urdf = final / fetch_urdf_path().name
    if urdf.exists():
        return str(urdf)
    final.parent.mkdir(parents=True, exist_ok=True)
    tmp = Path(tempfile.mkdtemp(prefix=final.name + ".tmp", dir=final.parent))
    try:
        _generate(tmp, mode, max_faces)
        try:
            os.rename(tmp, final)
        except OSError:
            if not urdf.exists():  # not a concurrent writer that won the race
                raise
    finally:
        if tmp.exists():
            shutil.rmtree(tmp, ignore_errors=True)
    return str(urdf)


__all__ = ["fetch_render_urdf", "RENDER_MESH_MODES", "DEFAULT_MAX_FACES", "cache_root"]
