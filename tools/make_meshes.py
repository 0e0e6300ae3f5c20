"""Regenerate the small mesh files shipped in ``scenarios/meshes/`` (run from the repo root).

    .venv/bin/python tools/make_meshes.py

``wall.obj``: a closed box slab 2 m thick, 40 m wide (y) and 60 m tall (z), centred on the
origin; ``scenarios/mesh-wall.toml`` translates it into its 60 m box so that it cuts the
box at x = 30 m except for a 20 m gap at large y.
"""

from __future__ import annotations

from pathlib import Path

import trimesh

MESH_DIR = Path(__file__).resolve().parents[1] / "scenarios" / "meshes"


def wall() -> trimesh.Trimesh:
    """The slab of ``wall.obj`` (12 triangles, watertight)."""
    return trimesh.creation.box(extents=(2.0, 40.0, 60.0))


def main() -> None:
    """Write every mesh file."""
    MESH_DIR.mkdir(parents=True, exist_ok=True)
    mesh = wall()
    assert mesh.is_watertight
    (MESH_DIR / "wall.obj").write_text(mesh.export(file_type="obj", include_normals=False))
    print(f"wrote {MESH_DIR / 'wall.obj'}")


if __name__ == "__main__":
    main()
