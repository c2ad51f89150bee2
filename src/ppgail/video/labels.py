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


def label_path(image: Path) -> Path:
    """The label file of an image: ``.../images/<split>/x.jpg`` -> ``.../labels/<split>/x.txt``
    (ultralytics' convention), or next to the image when there is no ``images`` folder."""
    parts = list(Path(image).parts)
    if "images" not in parts:
        return Path(image).with_suffix(".txt")
    idx = len(parts) - 1 - parts[::-1].index("images")
    return Path(*parts[:idx], "labels", *parts[idx + 1:]).with_suffix(".txt")


def _starts(size: int, tile: int, stride: int) -> list[int]:
    if size <= tile:
        return [0]
    out = list(range(0, size - tile, stride))
    return out + [size - tile]


def tile_dataset(data: str | Path, out_dir: str | Path, tile: int, overlap: float = 0.25,
                 min_visible: float = 0.5) -> Path:
    """Cut every image of a YOLO dataset into ``tile`` x ``tile`` crops at native resolution
    (neighbours overlapping by ``overlap``), with the boxes clipped to each crop (kept when at
    least ``min_visible`` of a box is inside); returns the new ``data.yaml``.

    Small fish stay at their size in pixels (16 px prey at 1080² would shrink to 9 px at
    imgsz 640), and one training step costs a crop, not a frame. A model trained on crops is
    fully convolutional: run it on whole frames at their native size (``detector.imgsz`` =
    the frame width rounded up to a multiple of 32).
    """
    import cv2
    import numpy as np

    info = validate_dataset(data)
    spec = yaml.safe_load(Path(info["data_yaml"]).read_text())
    base = Path(spec.get("path") or Path(info["data_yaml"]).parent)
    if not base.is_absolute():
        base = (Path(info["data_yaml"]).parent / base).resolve()
    if tile < 32:
        raise LabelError(f"tile size must be >= 32 px, got {tile}")
    if not 0 <= overlap < 1:
        raise LabelError(f"tile overlap must be in [0, 1), got {overlap}")
    out_dir = Path(out_dir)
    stride = max(1, int(round(tile * (1 - overlap))))
    for split in ("train", "val"):
        (out_dir / "images" / split).mkdir(parents=True, exist_ok=True)
        (out_dir / "labels" / split).mkdir(parents=True, exist_ok=True)
        img_dir = base / spec[split]
        for im in sorted(p for p in img_dir.iterdir() if p.suffix.lower() in IMAGE_SUFFIXES):
            img = cv2.imread(str(im), cv2.IMREAD_COLOR)
            if img is None:
                raise LabelError(f"{im}: cannot read the image")
            H, W = img.shape[:2]
            lab = label_path(im)
            rows = [ln.split() for ln in lab.read_text().splitlines() if ln.strip()] if lab.exists() else []
            cls = np.array([int(r[0]) for r in rows], int)
            b = np.array([[float(v) for v in r[1:]] for r in rows], float).reshape(-1, 4)
            x0, x1 = (b[:, 0] - b[:, 2] / 2) * W, (b[:, 0] + b[:, 2] / 2) * W
            y0, y1 = (b[:, 1] - b[:, 3] / 2) * H, (b[:, 1] + b[:, 3] / 2) * H
            area = np.maximum((x1 - x0) * (y1 - y0), 1e-9)
            for ty in _starts(H, tile, stride):
                for tx in _starts(W, tile, stride):
                    th, tw = min(tile, H - ty), min(tile, W - tx)
                    cx0, cx1 = np.clip(x0 - tx, 0, tw), np.clip(x1 - tx, 0, tw)
                    cy0, cy1 = np.clip(y0 - ty, 0, th), np.clip(y1 - ty, 0, th)
                    keep = (cx1 - cx0) * (cy1 - cy0) >= min_visible * area
                    stem = f"{im.stem}_{tx}_{ty}"
                    with atomic_path(out_dir / "images" / split / f"{stem}{im.suffix}") as tmp:
                        if not cv2.imwrite(str(tmp), img[ty:ty + th, tx:tx + tw]):
                            raise LabelError(f"{tmp}: cannot write a tile image")
                    lines = [f"{c} {(a + e) / 2 / tw:.6f} {(f + g) / 2 / th:.6f} {(e - a) / tw:.6f} {(g - f) / th:.6f}"
                             for c, a, e, f, g in zip(cls[keep], cx0[keep], cx1[keep], cy0[keep], cy1[keep],
                                                      strict=True)]
                    with atomic_path(out_dir / "labels" / split / f"{stem}.txt") as tmp:
                        tmp.write_text("\n".join(lines) + ("\n" if lines else ""))
    y = out_dir / "data.yaml"
    with atomic_path(y) as tmp:
        tmp.write_text(yaml.safe_dump({"path": str(out_dir.resolve()), "train": "images/train",
                                       "val": "images/val", "names": spec["names"]}, sort_keys=False))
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
            lab = label_path(im)
            if lab.exists():
                boxes += check_label_file(lab, len(names))
        if boxes == 0:
            raise LabelError(f"{img_dir}: none of its {len(imgs)} images has a label file with boxes "
                             "under the matching labels/ folder")
        out[split] = {"images": len(imgs), "boxes": boxes}
    return out
