"""crl.data.scene_sets: the named scene sets, and the writer's --scenes that renders them."""
from pathlib import Path

import pytest

from crl.data.synthetic import write as write_synthetic
from crl.data.scene_sets import SCENE_SETS, scene_flags

SMALL = ["--count", "2", "--height", "64", "--width", "128", "--max-disparity", "16", "--seed", "3"]


def files_of(root: Path) -> dict:
    return {path.relative_to(root): path.read_bytes() for path in sorted(root.rglob("*")) if path.is_file()}


def test_each_later_set_adds_to_the_one_before():
    # The recipe's progression: every set from ground on keeps the ground set's flags first.
    for name in ("mixed", "thin", "lens", "photos", "curved"):
        assert scene_flags(name)[:4] == scene_flags("ground")
    assert scene_flags("curved")[:len(scene_flags("lens"))] == scene_flags("lens")
    assert scene_flags("photos")[:len(scene_flags("thin"))] == scene_flags("thin")


def test_scene_flags_is_a_copy():
    scene_flags("first").append("--thin")
    assert SCENE_SETS["first"] == ["--far-background", "0"]


def test_an_unknown_set_is_refused_with_the_names():
    with pytest.raises(ValueError, match="no scene set 'sky'; the sets are first, refined"):
        scene_flags("sky")


@pytest.mark.parametrize("name", ["first", "curved"])
def test_a_named_set_renders_the_same_files_as_its_flags(tmp_path, name):
    write_synthetic.main(["--root", str(tmp_path / "named"), *SMALL, "--scenes", name])
    write_synthetic.main(["--root", str(tmp_path / "flags"), *SMALL, *scene_flags(name)])
    named, flags = files_of(tmp_path / "named"), files_of(tmp_path / "flags")
    assert len(named) >= 6 and named == flags


def test_flags_beside_a_set_override_its_own(tmp_path):
    write_synthetic.main(["--root", str(tmp_path / "named"), *SMALL, "--scenes", "lens", "--blur", "0"])
    write_synthetic.main(["--root", str(tmp_path / "flags"), *SMALL, *scene_flags("thin")])
    write_synthetic.main(["--root", str(tmp_path / "lens"), *SMALL, "--scenes", "lens"])
    named = files_of(tmp_path / "named")
    assert named == files_of(tmp_path / "flags") and named != files_of(tmp_path / "lens")


def test_write_synthetic_refuses_an_unknown_set(tmp_path, capsys):
    with pytest.raises(SystemExit):
        write_synthetic.main(["--root", str(tmp_path), *SMALL, "--scenes", "sky"])
    assert "invalid choice: 'sky'" in capsys.readouterr().err
