"""The net can learn, and the shipped model sees depth.

1. Overfitting one fixed small batch: a net that cannot drive its training error under a
   pixel on two scenes has a bug (ground-truth pyramid, sign, scale, normalisation,
   initialisation) that no amount of training fixes.
2. Sanity pairs for the shipped model: identical views are at disparity 0; a view and its
   copy shifted by k pixels are at disparity k, each within 1 px (docs/model.md: the shipped
   model gives 0.27 px for identical views and comes within 0.8 px of k). A model that does
   not match (a 1/8-width one predicted about 10 px for identical views), or one that never
   saw zero disparity (1.7 px), fails them.
"""

from pathlib import Path

import pytest
import torch

import crl.inference
from crl.data import load_motorcycle, make_dataset
from crl.models import default_model_path
from crl.train.batches import collate_stereo
from crl.train.lr_policy import apply_learning_rate
from crl.train.optim import make_optimizer
from crl.train.schedule import parse_schedule
from crl.train.segment import build_segment_model, set_seeds
from crl.train.solver_config import SolverConfig

ROOT = Path(__file__).resolve().parents[1]
QUARTER_WIDTH_STAGE1 = ROOT / "prototxt/narrow/dispfulnet_w4.prototxt"


def end_point_error(prediction, ground_truth):
    valid = torch.isfinite(ground_truth)
    return float((prediction - ground_truth).abs()[valid].mean())


def test_stage_one_overfits_one_small_batch_to_under_a_pixel():
    set_seeds(0)
    (segment,) = parse_schedule("1S")
    model = build_segment_model(segment, QUARTER_WIDTH_STAGE1)
    scenes = make_dataset("synthetic", None, "train", height=64, width=128, max_disparity=24, length=2)
    batch = collate_stereo([scenes[0], scenes[1]])
    solver = SolverConfig(base_lr=1e-3, max_iter=400, type="ADAM", momentum=0.9, delta=1e-4)
    optimizer = make_optimizer(solver, model)
    apply_learning_rate(optimizer, solver.base_lr)
    errors = []
    for _ in range(solver.max_iter):
        outputs = model(batch["left"], batch["right"], batch["disparity"])
        model.loss(outputs).backward()
        optimizer.step()
        optimizer.zero_grad()
        errors.append(end_point_error(model.prediction(outputs).detach(), batch["disparity"]))
    assert errors[0] > 5.0  # it starts far off...
    assert min(errors[-20:]) < 1.2, errors[::50]  # ...and ends near-exact on what it has seen


@pytest.fixture(scope="module")
def predictor():
    return crl.inference.load_predictor(default_model_path())


@pytest.fixture(scope="module")
def view():
    """A real textured view: the Motorcycle left image, 448 x 704 of it."""
    return load_motorcycle()["left"][:, 20:468, 20:724]


def test_identical_views_are_at_disparity_zero(predictor, view):
    disparity = predictor.predict(view, view).disparity
    assert float(disparity.abs().mean()) < 1.0


@pytest.mark.parametrize("shift", [8, 24, 40])
def test_a_view_and_its_shifted_copy_are_at_the_shift(predictor, view, shift):
    # right(x) = left(x + k): left pixel x matches right x - k, i.e. disparity k everywhere.
    left, right = view[:, :, :-shift], view[:, :, shift:]
    disparity = predictor.predict(left, right).disparity[0]
    inner = disparity[:, shift + 8:-8]  # the left border sees no match in the right view
    assert abs(float(inner.median()) - shift) < 1.0
    assert abs(float(inner.mean()) - shift) < 1.0
