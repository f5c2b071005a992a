"""Folders of image files: a generated set written as PNG files (``python -m ptzlab noise``) and any
folder of images read back as one array.

:func:`write_png_folder` writes ``out/00000.png …`` plus ``out/manifest.json`` (the files it lists, the
``complete`` flag last); :func:`load_image_folder` reads exactly the files a ptzlab manifest lists, or
every image file of a folder without one (your own images). :func:`cli` is ``python -m ptzlab noise``.
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import numpy as np

from ptzlab.base.inputs import InputError, int_in, seed_value
from ptzlab.base.output_files import (
    OutOfSpace,
    atomic_output,
    check_free_space,
    check_not_empty,
    check_output_dir,
    note_on_interrupt,
    write_json_atomic,
)
from ptzlab.base.progress import progress_bar
from ptzlab.data import (
    sets,
)  # sets.build_chunk looked up at each call: a stub of it reaches here too
from ptzlab.data.cache import GENERATOR_VERSION, _remove_stale
from ptzlab.noise import fields as noise

__all__ = ["IMAGE_SUFFIXES", "MAX_PNG_COUNT", "load_image_folder", "write_png_folder", "cli"]

IMAGE_SUFFIXES = (".png", ".jpg", ".jpeg", ".bmp", ".tif", ".tiff", ".webp")


def _png_names(count: int) -> list[str]:
    """The file names ``python -m ptzlab noise`` gives ``count`` images: ``00000.png`` ... (at least 5 digits)."""
    digits = max(5, len(str(count - 1)))
    return [f"{i:0{digits}d}.png" for i in range(count)]


def _manifest_listing(folder: Path, strict: bool) -> tuple[dict, list[str]] | None:
    """The manifest of an image folder and the file names it lists, or None when there is no ptzlab
    manifest (no ``manifest.json``, or one without a ``complete`` flag: not written by ptzlab).

    ``manifest['file_names']`` lists the files; manifests written before that field existed name them
    as ``'00000.png … 00099.png'`` under ``files`` with a ``count``. With ``strict``, a manifest that
    cannot be read or does not list its files is an InputError; otherwise it counts as no manifest.
    """
    file = folder / "manifest.json"
    if not file.is_file():
        return None
    try:
        manifest = json.loads(file.read_text())
    except (OSError, ValueError) as exc:
        if strict:
            raise InputError(
                f"image folder {str(folder)!r}: cannot read its manifest.json ({exc})"
            ) from None
        return None
    if not isinstance(manifest, dict) or "complete" not in manifest:
        return None
    names = manifest.get("file_names")
    if (
        names is None
        and isinstance(manifest.get("files"), str)
        and isinstance(manifest.get("count"), int)
    ):
        first = manifest["files"].split()[0]
        stem, _, suffix = first.partition(".")
        if stem and set(stem) == {"0"} and manifest["count"] > 0:
            names = [f"{i:0{len(stem)}d}.{suffix}" for i in range(manifest["count"])]
    valid = isinstance(names, list) and all(
        isinstance(n, str) and n and Path(n).name == n and n not in (".", "..") for n in names
    )
    if not valid:
        if strict:
            raise InputError(
                f"image folder {str(folder)!r}: its manifest.json does not list its image files "
                "(no valid 'file_names')"
            )
        return None
    return manifest, names


def load_image_folder(path, size: int | None = None) -> np.ndarray:
    """The images of a folder as one array: those its ``manifest.json`` lists, else all (sorted by name).
    Lesson 1 §9.

    A folder written by ``python -m ptzlab noise`` has a manifest, and the manifest is the truth: exactly
    the files it lists are read, in its order, and a manifest that says ``complete: false`` (the writing
    run was interrupted) is refused. A folder without one (your own images) is read whole.

    Parameters
    ----------
    path : str or Path
        A folder of image files (suffixes ``IMAGE_SUFFIXES``); grey images are converted to RGB.
    size : int > 0 or None
        None: every image must already be square and of one common side. An int: each image is
        centre-cropped to a square and resized to ``size``.

    Returns
    -------
    np.ndarray uint8 (N, S, S, 3), RGB

    Raises
    ------
    ValueError
        (an :class:`~ptzlab.base.inputs.InputError`) The folder is missing, holds no image files, its manifest
        is incomplete, unreadable or lists a missing file, a file cannot be read, or (size None) the
        images are not all square of one side.
    """
    import cv2

    folder = Path(path)
    if not folder.is_dir():
        raise InputError(f"image folder {str(folder)!r} does not exist or is not a folder")
    listing = _manifest_listing(folder, strict=True)
    if listing is not None:
        manifest, names = listing
        if manifest.get("complete") is not True:
            raise InputError(
                f"image folder {str(folder)!r} is incomplete: its manifest.json says "
                f"complete={manifest.get('complete')!r} (the run that wrote it was interrupted); "
                "write it again"
            )
        files = [folder / n for n in names]
        missing = [str(f) for f in files if not f.is_file()]
        if missing:
            raise InputError(
                f"image folder {str(folder)!r}: {len(missing)} file(s) its manifest.json lists are "
                f"missing, e.g. {missing[0]!r}"
            )
    else:
        files = sorted(
            p for p in folder.iterdir() if p.suffix.lower() in IMAGE_SUFFIXES and p.is_file()
        )
    if not files:
        raise InputError(
            f"image folder {str(folder)!r} holds no image files ({', '.join(IMAGE_SUFFIXES)})"
        )
    if size is not None:
        size = noise.check_int(size, "size", 1)
    images = []
    for file in files:
        img = cv2.imread(str(file), cv2.IMREAD_COLOR)
        if img is None:
            raise InputError(f"cannot read image file {str(file)!r} in folder {str(folder)!r}")
        img = cv2.cvtColor(img, cv2.COLOR_BGR2RGB)
        h, w = img.shape[:2]
        if size is None:
            if h != w:
                raise InputError(
                    f"image {str(file)!r} is {w}x{h}, not square; pass size= to crop and resize"
                )
            if images and img.shape != images[0].shape:
                raise InputError(
                    f"image {str(file)!r} is {w}x{h} but {str(files[0])!r} is "
                    f"{images[0].shape[1]}x{images[0].shape[0]}; pass size= to resize them all"
                )
        else:
            side = min(h, w)
            y0, x0 = (h - side) // 2, (w - side) // 2
            img = img[y0 : y0 + side, x0 : x0 + side]
            interp = cv2.INTER_AREA if side >= size else cv2.INTER_LINEAR
            img = cv2.resize(img, (size, size), interpolation=interp)
        images.append(img)
    return np.stack(images)


def _replaced_files(folder: Path, new_names: list[str]) -> list[Path]:
    """The files of an earlier set in ``folder`` that a new set of ``new_names`` does not overwrite.

    ``folder`` may be missing or empty, or hold an earlier ``python -m ptzlab noise`` set (its manifest
    lists its files): that set is replaced, and its files beyond the new ones must go. Image files that no
    ptzlab manifest lists are somebody's data: InputError, nothing is touched.
    """
    if not folder.is_dir():
        return []
    images = {
        p.name for p in folder.iterdir() if p.suffix.lower() in IMAGE_SUFFIXES and p.is_file()
    }
    if not images:
        return []
    listing = _manifest_listing(folder, strict=False)
    if listing is None:
        example = sorted(images)[0]
        raise InputError(
            f"--out {str(folder)!r} holds {len(images)} image file(s) (e.g. {example!r}) and no "
            "manifest of an earlier 'ptzlab noise' set; they are left alone: choose an empty or "
            "new folder"
        )
    old = set(listing[1])
    foreign = sorted(images - old)
    if foreign:
        raise InputError(
            f"--out {str(folder)!r} holds {len(foreign)} image file(s) that its manifest does not list "
            f"(e.g. {foreign[0]!r}); they are left alone: move them or choose an empty folder"
        )
    return [folder / n for n in sorted((images & old) - set(new_names))]


def _write_png(file: Path, image: np.ndarray, images_left: int) -> None:
    """Write one uint8 (S, S, 3) RGB image as a PNG through the output layer; a full disk is a one-line
    :class:`~ptzlab.base.output_files.OutOfSpace` (needing about the raw size of the ``images_left`` images)."""
    import cv2

    ok, data = cv2.imencode(".png", cv2.cvtColor(image, cv2.COLOR_RGB2BGR))
    if not ok:
        raise OSError(f"could not encode {file.name} as PNG")
    what = f"writing {file.name} and the {images_left - 1} PNG files after it"
    with atomic_output(file, what, needed=images_left * image.nbytes, check_first=False) as tmp:
        Path(tmp).write_bytes(data.tobytes())


MAX_PNG_COUNT = (
    10_000_000  # more images than this in one folder is a typo in --count, refused before any work
)


def write_png_folder(
    name: str,
    count: int,
    size: int,
    out,
    seed: int = 0,
    progress: bool = True,
    make_dirs: bool = False,
) -> Path:
    """Write a generated set as ``out/00000.png …`` plus ``out/manifest.json`` (complete flag last).
    Lesson 1 §9.

    The manifest lists every file (``file_names``); :func:`load_image_folder` reads exactly those. ``out``
    may be new, empty, or hold an earlier set written here: that set is replaced, and its files beyond
    the new set's are deleted (after the new manifest, still marked incomplete, is in place). A folder
    with image files that no ptzlab manifest lists is refused, and nothing in it is touched.

    Parameters
    ----------
    name : a noise kind or a generated set name (``all_noise``, ``shapes``, ``photos`` …)
    count, size : int > 0
    out : str or Path, the folder (created; its parent must exist unless ``make_dirs``)
    seed : int >= 0
    make_dirs : create missing parent folders of ``out``

    Returns
    -------
    Path of the folder.

    Raises
    ------
    ValueError
        bad settings; :class:`~ptzlab.base.inputs.InputError` for an ``out`` that is a file, cannot be
        written, or holds image files of somebody else's; :class:`~ptzlab.base.output_files.OutOfSpace` for a
        disk that fills up (the folder stays marked incomplete).
    """
    if name not in sets._PATTERNS:
        raise InputError(f"--kind must be one of {tuple(sets._PATTERNS)}, got {name!r}")
    count, size, seed = noise.check_common(count, size, seed)[:3]
    if count > MAX_PNG_COUNT:
        raise InputError(
            f"--count {count} is more than {MAX_PNG_COUNT:,} images for one folder; write fewer "
            "(or several folders)"
        )
    check_not_empty(out, "--out")
    names = _png_names(count)
    folder = Path(out)
    if folder.exists() and not folder.is_dir():
        raise InputError(f"--out {str(folder)!r} is a file, not a folder")
    _replaced_files(folder, names)  # refuses a folder of somebody's images before any work
    first_chunk = sets.build_chunk(
        name, 0, min(count, sets.CHUNK), size, seed
    )  # bad settings fail before any writing
    folder = check_output_dir(folder, "--out", make_dirs)
    # before any work: the least the set takes (a PNG of noise is at least 1/20 of its raw bytes; shapes compress best)
    check_free_space(
        folder, count * size * size * 3 // 20, f"writing {count} PNG files of {size} px"
    )
    _remove_stale(folder)
    stale = _replaced_files(folder, names)
    manifest = {
        "name": name,
        "kind": sets._DESCRIPTIONS[name],
        "seed": seed,
        "count": count,
        "side": size,
        "format": "png",
        "files": f"{names[0]} … {names[-1]}",
        "file_names": names,
        "generator_version": GENERATOR_VERSION,
        "complete": False,
    }
    write_json_atomic(
        folder / "manifest.json", manifest, indent=2
    )  # the folder is incomplete from here on
    for file in stale:
        file.unlink(missing_ok=True)
    with (
        note_on_interrupt(
            f"the folder {str(folder)!r} is marked incomplete (its manifest says complete=false, "
            "readers refuse it): the same command writes it again"
        ),
        progress_bar(
            total=count, desc=f"writing {name} PNGs", unit="img", disable=not progress
        ) as bar,
    ):
        for start in range(0, count, sets.CHUNK):
            stop = min(count, start + sets.CHUNK)
            chunk = first_chunk if start == 0 else sets.build_chunk(name, start, stop, size, seed)
            for offset, img in enumerate(chunk):
                _write_png(folder / names[start + offset], img, count - start - offset)
            bar.update(stop - start)
    manifest["complete"] = True
    write_json_atomic(folder / "manifest.json", manifest, indent=2)
    return folder


def cli(argv: list[str]) -> int:
    """``python -m ptzlab noise --kind fractal --count 10000 --size 256 --out DIR [--seed 0]``.
    Lesson 1 §9."""
    parser = argparse.ArgumentParser(
        prog="python -m ptzlab noise",
        description="write a noise data set as PNG files + manifest.json",
    )
    parser.add_argument(
        "--kind",
        required=True,
        choices=tuple(sets._PATTERNS),
        help="noise kind or data set to write",
    )
    parser.add_argument(
        "--count", type=int_in(1, MAX_PNG_COUNT), required=True, help="number of images"
    )
    parser.add_argument(
        "--size",
        type=int_in(1, noise.MAX_SIZE),
        default=256,
        help="image side in pixels (default 256)",
    )
    parser.add_argument(
        "--out",
        required=True,
        help="output folder: new, empty, or an earlier set written here (replaced); its parent "
        "must exist (see --make-dirs)",
    )
    parser.add_argument(
        "--make-dirs", action="store_true", help="create the parent folders of --out"
    )
    parser.add_argument("--seed", type=seed_value, default=0)
    parser.add_argument("--no-progress", action="store_true", help="hide the progress bar")
    args = parser.parse_args(argv)
    try:
        folder = write_png_folder(
            args.kind,
            args.count,
            args.size,
            args.out,
            args.seed,
            progress=not args.no_progress,
            make_dirs=args.make_dirs,
        )
    except OutOfSpace:  # not a bad option: python -m ptzlab prints it without the pointer to --help
        raise
    except ValueError as err:  # bad settings (e.g. a size the periods do not divide) or a bad --out
        parser.error(str(err))
    print(
        f"wrote {args.count} {args.kind} images ({args.size}x{args.size}) and manifest.json to {folder}"
    )
    return 0
