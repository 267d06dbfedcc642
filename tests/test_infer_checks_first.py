"""`crl infer` checks its inputs, its model and its flags before it makes the output folder:
a run refused for any of them leaves nothing behind, even when the bad pair is not the first."""

import numpy as np
import pytest

from crl.cli import main
from crl.data.images import write_rgb

from inference_fixtures import write_checkpoint


@pytest.fixture(scope="module")
def checkpoint(tmp_path_factory):
    return write_checkpoint(tmp_path_factory.mktemp("ckpt") / "crl.pt", stages=("dispfulnet",))


def write_pairs(folder, sizes):
    """One left/right pair of random views per (height, width) in `sizes`, named 0.png, 1.png..."""
    rng = np.random.default_rng(0)
    for side in ("left", "right"):
        (folder / side).mkdir(parents=True)
    for index, size in enumerate(sizes):
        for side in ("left", "right"):
            write_rgb(folder / side / f"{index}.png", rng.integers(0, 256, (*size, 3), np.uint8))
    return folder / "left", folder / "right"


def refused(capsys, tmp_path, arguments, message):
    """Run `crl infer ARGUMENTS --output tmp/out/sub`: refused with `message`, no folder made."""
    out = tmp_path / "out" / "sub"
    assert main(["infer", *arguments, "--output", str(out), "--format", "npy"]) == 2
    err = capsys.readouterr().err
    assert message in err and err.count("\n") == 1
    assert not (tmp_path / "out").exists()
    return err


def test_a_size_mismatch_in_a_later_pair_leaves_no_folder(checkpoint, tmp_path, capsys):
    left, right = write_pairs(tmp_path, [(64, 100)] * 3)
    write_rgb(right / "2.png", np.zeros((64, 90, 3), np.uint8))
    refused(capsys, tmp_path, ["--left", str(left), "--right", str(right), "--checkpoint",
                               str(checkpoint), "--no-progress"],
            f"stereo pair sizes differ: {left / '2.png'} is 100 x 64, {right / '2.png'} is 90 x 64")


def test_a_file_that_is_not_an_image_leaves_no_folder(checkpoint, tmp_path, capsys):
    left, right = write_pairs(tmp_path, [(64, 100)] * 2)
    (left / "1.png").write_text("not an image")
    refused(capsys, tmp_path, ["--left", str(left), "--right", str(right), "--checkpoint",
                               str(checkpoint), "--no-progress"],
            f"{left / '1.png'}: unreadable or truncated image file")


def test_a_bad_checkpoint_leaves_no_folder(tmp_path, capsys):
    left, right = write_pairs(tmp_path, [(64, 100)])
    bad = tmp_path / "bad.pt"
    bad.write_bytes(b"PK\x03\x04 not a model file")
    refused(capsys, tmp_path, ["--left", str(left / "0.png"), "--right", str(right / "0.png"),
                               "--checkpoint", str(bad)], str(bad))


@pytest.mark.parametrize("flags, message", [
    (["--max-megapixels", "0"], "--max-megapixels: expected a positive number of megapixels, "
                                "found 0"),
    (["--max-megapixels", "0.005"], "--max-megapixels 0.005: for the pair "),
    (["--scale", "0.5", "--pad"], "--scale: expected a positive factor, without --pad"),
    (["--fuse", "--compile"], "fuse and compile"),
])
def test_bad_flags_are_named_and_leave_no_folder(checkpoint, tmp_path, capsys, flags, message):
    left, right = write_pairs(tmp_path, [(64, 100)])
    err = refused(capsys, tmp_path, ["--left", str(left / "0.png"), "--right", str(right / "0.png"),
                                     "--checkpoint", str(checkpoint), *flags], message)
    assert "max_megapixels" not in err


def test_a_good_run_makes_the_folder(checkpoint, tmp_path):
    left, right = write_pairs(tmp_path, [(64, 100)] * 2)
    out = tmp_path / "out" / "sub"
    assert main(["infer", "--left", str(left), "--right", str(right), "--checkpoint",
                 str(checkpoint), "--output", str(out), "--format", "npy", "--no-progress"]) == 0
    assert sorted(p.name for p in out.iterdir()) == ["0.npy", "1.npy"]
