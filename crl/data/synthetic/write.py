"""Writes synthetic scenes to disk in the SceneFlow FlyingThings3D layout.

    python -m crl.data.synthetic.write --root DIR --count 200 [--split train] [--seed 0]
        [--workers N] [--scenes SET] [scene flags: --height H --width W --max-disparity D
        --objects LOW HIGH --far-background F --grain G --ground G --thin T --photos P --blur B
        --curved C; crl.data.synthetic.options]

Files (10 frames, 0006..0015, per sequence, like FlyingThings3D; letter A):
    frames_cleanpass/TRAIN/A/0000/{left,right}/0006.png
    disparity/TRAIN/A/0000/{left,right}/0006.pfm
    occlusions/TRAIN/A/0000/left/0006.png         (255 = occluded in the right view)
The FlyingThings3D loader reads the result unchanged.
"""

from __future__ import annotations

import argparse
import dataclasses
import multiprocessing
import os
import sys
from concurrent.futures import ProcessPoolExecutor

import cv2
import numpy as np
from tqdm import tqdm

from crl.data.images import write_rgb
from crl.data.pfm import write_pfm
from crl.data.scene_sets import SCENE_SETS, scene_flags
from crl.data.synthetic.dataset import SyntheticStereo, to_uint8
from crl.data.synthetic.options import add_scene_arguments, options_from_args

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


def write_sceneflow(dataset: SyntheticStereo, root, progress: bool = False, workers: int = 1) -> list[str]:
    """Writes every sample of `dataset` (split "train" -> TRAIN, "test" -> TEST) under `root`.

    With `workers` > 1 the samples are rendered in that many processes; each sample depends
    only on its index, so the files are the same as with one. Returns the sample names the
    FlyingThings3D loader will report.
    """
    if dataset.split not in _SPLIT_DIRS:
        raise ValueError(f"write_sceneflow: dataset split must be 'train' or 'test', got {dataset.split!r}")
    if workers < 1:
        raise ValueError(f"write_sceneflow: workers must be >= 1, got {workers}")
    indices = range(len(dataset))
    bar = dict(desc="writing synthetic SceneFlow", total=len(dataset), disable=not progress)
    if workers == 1:
        names = [_write_sample(dataset, root, index) for index in tqdm(indices, **bar)]
    else:
        # Spawned, not forked: a fork of a process whose OpenMP threads have run (torch) can hang.
        context = multiprocessing.get_context("spawn")
        with ProcessPoolExecutor(workers, mp_context=context, initializer=_hold_dataset,
                                 initargs=(dataset, root)) as pool:
            # Chunks of a few samples keep the pickling overhead small beside a 50 ms render.
            names = list(tqdm(pool.map(_write_held_sample, indices, chunksize=8), **bar))
    return [name.replace(os.sep, "/") for name in names]


def _write_sample(dataset: SyntheticStereo, root, index: int) -> str:
    scene = dataset.rendering(index)
    paths = sample_paths(os.fspath(root), _SPLIT_DIRS[dataset.split], index)
    for path in paths.values():
        os.makedirs(os.path.dirname(path), exist_ok=True)
    write_rgb(paths["left"], to_uint8(scene.left))
    write_rgb(paths["right"], to_uint8(scene.right))
    write_pfm(paths["disparity"], scene.disparity)
    write_pfm(paths["right_disparity"], scene.right_disparity)
    if not cv2.imwrite(paths["occlusion"], scene.occluded.astype(np.uint8) * 255):
        raise OSError(f"{paths['occlusion']}: could not write occlusion mask")
    return os.path.relpath(os.path.splitext(paths["disparity"])[0], os.path.join(root, "disparity"))


_held: tuple = ()  # (dataset, root) in a worker process: sent once, not with every index


def _hold_dataset(dataset: SyntheticStereo, root) -> None:
    global _held
    cv2.setNumThreads(1)  # one process a core: OpenCV's own threads would oversubscribe it
    _held = (dataset, root)


def _write_held_sample(index: int) -> str:
    return _write_sample(*_held, index)


def main(argv=None) -> None:
    parser = argparse.ArgumentParser(prog="python -m crl.data.synthetic.write",
                                     description="Write synthetic stereo data in the SceneFlow layout.")
    parser.add_argument("--root", required=True, help="output directory")
    parser.add_argument("--count", type=int, required=True, help="number of samples")
    parser.add_argument("--split", choices=sorted(_SPLIT_DIRS), default="train")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--workers", type=int, default=1,
                        help="processes rendering the scenes (default 1; the files do not depend on it)")
    add_scene_arguments(parser)
    parser.add_argument("--scenes", choices=list(SCENE_SETS), metavar="SET",
                        help="a named set of the flags above, as crl.data.scene_sets lists them "
                        f"({', '.join(SCENE_SETS)}); flags given beside it override its own")
    args = parser.parse_args(argv)
    if args.scenes:  # the set's flags first, so that any given on the command line win
        args = parser.parse_args(scene_flags(args.scenes) + list(sys.argv[1:] if argv is None else argv))
    if args.workers < 1:
        parser.error(f"--workers must be >= 1, got {args.workers}")
    try:
        options = options_from_args(args)
    except ValueError as error:
        parser.error(str(error))
    dataset = SyntheticStereo(args.count, args.seed, args.split, **dataclasses.asdict(options))
    write_sceneflow(dataset, args.root, progress=True, workers=args.workers)


if __name__ == "__main__":
    main()
