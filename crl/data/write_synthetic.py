"""Writes synthetic scenes to disk in the SceneFlow FlyingThings3D layout.

    python -m crl.data.write_synthetic --root DIR --count 200 [--split train] [--seed 0]
        [--far-background F] [--objects LOW HIGH] [--grain G] [--ground G] [--tilt T] [--thin T]
        [--photos P] [--blur B] [--curved C]

Files (10 frames, 0006..0015, per sequence, like FlyingThings3D; letter A):
    frames_cleanpass/TRAIN/A/0000/{left,right}/0006.png
    disparity/TRAIN/A/0000/{left,right}/0006.pfm
    occlusions/TRAIN/A/0000/left/0006.png         (255 = occluded in the right view)
The FlyingThings3D loader reads the result unchanged.
"""

from __future__ import annotations

import argparse
import os

import cv2
import numpy as np
from tqdm import tqdm

from crl.data.images import write_rgb
from crl.data.pfm import write_pfm
from crl.data.scene_options import add_scene_arguments, check_scene_options, scene_knobs
from crl.data.synthetic import SyntheticStereo, to_uint8

FRAMES_PER_SEQUENCE = 10
FIRST_FRAME = 6  # FlyingThings3D numbers the frames of a sequence 0006..0015
_SPLIT_DIRS = {"train": "TRAIN", "test": "TEST"}


def sample_paths(root: str, split_dir: str, index: int, render_pass: str = "cleanpass") -> dict[str, str]:
    """The SceneFlow paths of sample `index`."""
    sequence = f"{index // FRAMES_PER_SEQUENCE:04d}"
    frame = f"{FIRST_FRAME + index % FRAMES_PER_SEQUENCE:04d}"
    frames = os.path.join(root, f"frames_{render_pass}", split_dir, "A", sequence)
    disparity = os.path.join(root, "disparity", split_dir, "A", sequence)
    return {
        "left": os.path.join(frames, "left", frame + ".png"),
        "right": os.path.join(frames, "right", frame + ".png"),
        "disparity": os.path.join(disparity, "left", frame + ".pfm"),
        "right_disparity": os.path.join(disparity, "right", frame + ".pfm"),
        "occlusion": os.path.join(root, "occlusions", split_dir, "A", sequence, "left", frame + ".png"),
    }


def write_sceneflow(dataset: SyntheticStereo, root, progress: bool = False) -> list[str]:
    """Writes every sample of `dataset` (split "train" -> TRAIN, "test" -> TEST) under `root`.

    Returns the sample names the FlyingThings3D loader will report.
    """
    if dataset.split not in _SPLIT_DIRS:
        raise ValueError(f"write_sceneflow: dataset split must be 'train' or 'test', got {dataset.split!r}")
    split_dir = _SPLIT_DIRS[dataset.split]
    names = []
    for index in tqdm(range(len(dataset)), desc="writing synthetic SceneFlow", disable=not progress):
        scene = dataset.rendering(index)
        paths = sample_paths(os.fspath(root), split_dir, index)
        for path in paths.values():
            os.makedirs(os.path.dirname(path), exist_ok=True)
        write_rgb(paths["left"], to_uint8(scene.left))
        write_rgb(paths["right"], to_uint8(scene.right))
        write_pfm(paths["disparity"], scene.disparity)
        write_pfm(paths["right_disparity"], scene.right_disparity)
        if not cv2.imwrite(paths["occlusion"], scene.occluded.astype(np.uint8) * 255):
            raise OSError(f"{paths['occlusion']}: could not write occlusion mask")
        names.append(
            os.path.relpath(os.path.splitext(paths["disparity"])[0], os.path.join(root, "disparity"))
        )
    return [name.replace(os.sep, "/") for name in names]


def main(argv=None) -> None:
    parser = argparse.ArgumentParser(description="Write synthetic stereo data in the SceneFlow layout.")
    parser.add_argument("--root", required=True, help="output directory")
    parser.add_argument("--count", type=int, required=True, help="number of samples")
    parser.add_argument("--split", choices=sorted(_SPLIT_DIRS), default="train")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--height", type=int, default=384)
    parser.add_argument("--width", type=int, default=768)
    parser.add_argument("--max-disparity", type=float, default=128.0)
    parser.add_argument(
        "--far-background", type=float, default=0.25,
        help="fraction of scenes whose background is far, at 0 to 2 px disparity (default 0.25)",
    )
    add_scene_arguments(parser)
    args = parser.parse_args(argv)
    try:
        check_scene_options(flags=True, far_background=args.far_background, **scene_knobs(args))
    except ValueError as error:
        parser.error(str(error))
    dataset = SyntheticStereo(
        args.count, args.seed, args.split, args.height, args.width, args.max_disparity,
        far_background=args.far_background, **scene_knobs(args),
    )
    write_sceneflow(dataset, args.root, progress=True)


if __name__ == "__main__":
    main()
