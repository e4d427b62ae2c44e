"""Write the pictures of docs/gallery/ by running every script in examples/.

Run ``python docs/build_gallery.py`` after changing an example; it runs each script at its
full (chapter) size into a temporary folder and copies the PNGs here (the grid files are
not kept).  The pictures are stored as 256-colour palette PNGs, which keeps each well
under 300 kB.
"""

from __future__ import annotations

import importlib.util
import shutil
import tempfile
import warnings
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
GALLERY = Path(__file__).with_name("gallery")


def main() -> None:
    GALLERY.mkdir(exist_ok=True)
    with tempfile.TemporaryDirectory() as tmp:
        for script in sorted((ROOT / "examples").glob("*.py")):
            spec = importlib.util.spec_from_file_location(script.stem, script)
            mod = importlib.util.module_from_spec(spec)
            spec.loader.exec_module(mod)
            with warnings.catch_warnings():
                warnings.simplefilter("ignore")
                written = mod.main(["--out", tmp])
            for path in written:
                if path.suffix == ".png":
                    _save_small(path, GALLERY / path.name)


def _save_small(src: Path, dst: Path) -> None:
    """Copy a PNG as a 256-colour palette image (grid pictures have few colours)."""
    try:
        from PIL import Image
    except ImportError:  # pragma: no cover - pillow comes with matplotlib
        shutil.copy(src, dst)
        return
    with Image.open(src) as im:
        rgb = im.convert("RGB")
    scale, colors = 1.0, 256
    while True:   # noisy property maps: smaller and fewer colours until under 300 kB
        w, h = rgb.size
        small = rgb if scale == 1.0 else rgb.resize((int(w * scale), int(h * scale)),
                                                    Image.LANCZOS)
        small.quantize(colors=colors, method=Image.Quantize.MEDIANCUT).save(dst, optimize=True)
        if dst.stat().st_size < 280_000 or scale < 0.3:
            return
        scale, colors = 0.8 * scale, max(64, colors // 2)


if __name__ == "__main__":
    main()
