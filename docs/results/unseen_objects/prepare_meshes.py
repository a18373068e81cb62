"""Textured meshes the project never used in development, for the benchmark recipe's unseen-object check.

robosuite's grocery objects (MIT licence; its wheel from PyPI, not installed): a cereal box, a soda can, a
milk carton and a lemon, each written as OBJ + MTL + its texture into OUT/NAME/, metres as in robosuite (the
synthetic generator takes a mesh under 5 units to be in metres), +z up.

    pip download robosuite==1.5.2 --no-deps -d WHEEL_DIR
    python docs/results/unseen_objects/prepare_meshes.py WHEEL_DIR/robosuite-1.5.2-py3-none-any.whl OUT
"""

from __future__ import annotations

import re
import sys
import zipfile
from pathlib import Path

ASSETS = "robosuite/models/assets"
TEXTURES = {"cereal": "cereal", "can": "soda", "milk": "ceramic", "lemon": "lemon"}  # from the objects' XML


def write_object(wheel: zipfile.ZipFile, name: str, out: Path) -> Path:
    """OUT/NAME/NAME.obj with an MTL whose one material maps the object's texture; returns the OBJ."""
    obj = wheel.read(f"{ASSETS}/objects/meshes/{name}.obj").decode()
    material = re.search(r"^usemtl (\S+)", obj, re.MULTILINE)
    folder = out / name
    folder.mkdir(parents=True, exist_ok=True)
    texture = TEXTURES[name]
    (folder / f"{name}.obj").write_text(re.sub(r"^mtllib .*$", f"mtllib {name}.mtl", obj, flags=re.MULTILINE))
    mtl = (
        f"newmtl {material.group(1) if material else 'material0'}\nKa 1 1 1\nKd 1 1 1\nmap_Kd {texture}.png\n"
    )
    (folder / f"{name}.mtl").write_text(mtl)
    (folder / f"{texture}.png").write_bytes(wheel.read(f"{ASSETS}/textures/{texture}.png"))
    return folder / f"{name}.obj"


def main(argv: list[str]) -> None:
    if len(argv) != 2:
        sys.exit(__doc__)
    wheel_path, out = Path(argv[0]), Path(argv[1])
    with zipfile.ZipFile(wheel_path) as wheel:
        for name in TEXTURES:
            print(write_object(wheel, name, out))


if __name__ == "__main__":
    main(sys.argv[1:])
