"""YOLO-format label sets (a Label Studio "YOLO" export, or the renderer's): validation.

Layout: ``data.yaml`` (``path``, ``train``, ``val``, ``names``) and, per split,
``images/<split>/*.jpg|png`` with ``labels/<split>/<stem>.txt`` holding one
``class cx cy w h`` line per box (normalised to [0, 1]). Label Studio exports
``classes.txt`` + ``images/`` + ``labels/`` without a split: :func:`dataset_yaml` writes a
``data.yaml`` for that case (train = val = images).
"""

from __future__ import annotations

from pathlib import Path

import yaml

from ppgail.data.schema import atomic_path

REQUIRED = ("prey",)
IMAGE_SUFFIXES = (".jpg", ".jpeg", ".png", ".bmp")


class LabelError(ValueError):
    """A label set in the wrong format; the message names the file, line and problem."""


def check_label_file(path: Path, n_classes: int) -> int:
    """Validate one YOLO label file; returns its number of boxes."""
    n = 0
    for i, line in enumerate(path.read_text().splitlines(), start=1):
        if not line.strip():
            continue
        parts = line.split()
        if len(parts) != 5:
            raise LabelError(f"{path}:{i}: expected 5 fields 'class cx cy w h' (YOLO detection "
                             f"format), got {len(parts)}: {line.strip()!r}")
        try:
            cls = int(parts[0])
            vals = [float(p) for p in parts[1:]]
        except ValueError as e:
            raise LabelError(f"{path}:{i}: fields must be numbers (class an integer): {line.strip()!r}") from e
        if not 0 <= cls < n_classes:
            raise LabelError(f"{path}:{i}: class {cls} is outside 0..{n_classes - 1} of data.yaml names")
        if not all(0.0 <= v <= 1.0 for v in vals):
            raise LabelError(f"{path}:{i}: box {vals} is not normalised to [0, 1] (pixel boxes? "
                             "export as YOLO with normalised coordinates)")
        n += 1
    return n


def dataset_yaml(root: str | Path) -> Path:
    """The ``data.yaml`` of a label folder (written for a Label Studio export without one)."""
    root = Path(root)
    if root.is_file():
        return root
    y = root / "data.yaml"
    if y.exists():
        return y
    classes = root / "classes.txt"
    if not classes.exists() or not (root / "images").is_dir():
        raise LabelError(f"{root}: not a YOLO label folder: expected data.yaml, or classes.txt with "
                         "images/ and labels/ (a Label Studio YOLO export)")
    names = [n.strip() for n in classes.read_text().splitlines() if n.strip()]
    text = yaml.safe_dump({"path": str(root.resolve()), "train": "images", "val": "images",
                           "names": dict(enumerate(names))}, sort_keys=False)
    with atomic_path(y) as tmp:
        tmp.write_text(text)
    return y


def validate_dataset(data: str | Path) -> dict:
    """Check a YOLO dataset (``data.yaml`` or its folder); returns counts per split."""
    y = dataset_yaml(data)
    try:
        spec = yaml.safe_load(y.read_text())
    except yaml.YAMLError as e:
        raise LabelError(f"{y}: not valid YAML ({e})") from e
    if not isinstance(spec, dict) or "names" not in spec:
        raise LabelError(f"{y}: needs 'names' (class names) and 'train'/'val' image folders")
    names = spec["names"]
    names = list(names.values()) if isinstance(names, dict) else list(names)
    missing = [n for n in REQUIRED if n not in names]
    if missing:
        raise LabelError(f"{y}: class names {names} lack {missing}; expected prey, predator, predator_head")
    base = Path(spec.get("path") or y.parent)
    if not base.is_absolute():
        base = (y.parent / base).resolve()
    out = {"data_yaml": str(y), "names": names}
    for split in ("train", "val"):
        if split not in spec:
            raise LabelError(f"{y}: no '{split}' entry")
        img_dir = base / spec[split]
        if not img_dir.is_dir():
            raise LabelError(f"{y}: {split} images folder {img_dir} does not exist")
        imgs = sorted(p for p in img_dir.iterdir() if p.suffix.lower() in IMAGE_SUFFIXES)
        if not imgs:
            raise LabelError(f"{img_dir}: no images ({', '.join(IMAGE_SUFFIXES)})")
        boxes = 0
        for im in imgs:
            parts = list(im.parts)
            idx = len(parts) - 1 - parts[::-1].index("images") if "images" in parts else None
            lab = Path(*parts[:idx], "labels", *parts[idx + 1:]).with_suffix(".txt") if idx is not None \
                else im.with_suffix(".txt")
            if lab.exists():
                boxes += check_label_file(lab, len(names))
        if boxes == 0:
            raise LabelError(f"{img_dir}: none of its {len(imgs)} images has a label file with boxes "
                             "under the matching labels/ folder")
        out[split] = {"images": len(imgs), "boxes": boxes}
    return out
