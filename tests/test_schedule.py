"""Schedule strings: the paper's notation (docs/conventions.md §4) and errors that point at the bad segment."""

import pytest

from crl.train.schedule import ScheduleError, parse_schedule


def test_paper_kitti_schedule():
    segments = parse_schedule("1F-1K-2F-2K-0K")
    assert [s.code for s in segments] == ["1F", "1K", "2F", "2K", "0K"]
    assert [s.dataset for s in segments] == ["flyingthings3d", "kitti2015", "flyingthings3d",
                                             "kitti2015", "kitti2015"]
    assert [s.stage for s in segments] == [1, 1, 2, 2, 0]
    assert [s.index for s in segments] == [0, 1, 2, 3, 4]


def test_batch_defaults_and_freezing():
    one, two, whole = parse_schedule("1S-2S-0S")
    assert (one.default_batch_size, two.default_batch_size, whole.default_batch_size) == (4, 4, 2)
    assert two.freezes_stage1 and not whole.freezes_stage1 and not one.freezes_stage1
    assert not one.is_cascade and two.is_cascade and whole.is_cascade


def test_lower_case_letters_and_custom_letter_map():
    assert parse_schedule("1f")[0].dataset == "flyingthings3d"
    assert parse_schedule("2X", datasets={"X": "synthetic"})[0].dataset == "synthetic"


@pytest.mark.parametrize("text, message", [
    ("", "non-empty"),
    ("1F-3F", r"col 4: stage '3'"),
    ("1F-2Q", r"col 5: dataset letter 'Q'"),
    ("1F--2F", r"col 4: segment ''"),
    ("1FF", "two characters"),
])
def test_bad_schedules(text, message):
    with pytest.raises(ScheduleError, match=message):
        parse_schedule(text)
