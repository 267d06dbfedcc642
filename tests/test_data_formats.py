"""PFM, KITTI 16-bit PNG and Middlebury calib.txt: round trips, byte layout, bad files."""

import re
import struct

import cv2
import numpy as np
import pytest

from crl.data import (
    StereoCalibration,
    StereoDataError,
    read_kitti_disparity,
    read_pfm,
    write_kitti_disparity,
    write_pfm,
)
from crl.data.images import read_rgb


@pytest.mark.parametrize("little_endian", [True, False])
@pytest.mark.parametrize("shape", [(5, 7), (4, 6, 3)])
def test_pfm_round_trip(tmp_path, little_endian, shape):
    array = np.random.default_rng(0).normal(size=shape).astype(np.float32)
    array.flat[3] = np.inf
    path = tmp_path / "x.pfm"
    write_pfm(path, array, little_endian=little_endian)
    np.testing.assert_array_equal(read_pfm(path), array)


def test_pfm_rows_are_stored_bottom_to_top_and_scale_sign_is_byte_order(tmp_path):
    # Hand-made big-endian file: 2 x 2 gray, rows stored bottom first.
    path = tmp_path / "hand.pfm"
    path.write_bytes(b"Pf\n2 2\n1.0\n" + struct.pack(">4f", 3.0, 4.0, 1.0, 2.0))
    np.testing.assert_array_equal(read_pfm(path), [[1.0, 2.0], [3.0, 4.0]])
    path.write_bytes(b"Pf 2 2 -1.0\n" + struct.pack("<4f", 3.0, 4.0, 1.0, 2.0))  # header on one line
    np.testing.assert_array_equal(read_pfm(path), [[1.0, 2.0], [3.0, 4.0]])


def test_pfm_errors_name_the_file(tmp_path):
    truncated = tmp_path / "truncated.pfm"
    write_pfm(truncated, np.zeros((10, 10), np.float32))
    truncated.write_bytes(truncated.read_bytes()[:-8])
    with pytest.raises(
        StereoDataError, match=r"truncated\.pfm: truncated PFM data \(392 bytes, expected 400"
    ):
        read_pfm(truncated)
    bad_magic = tmp_path / "bad.pfm"
    bad_magic.write_bytes(b"P6\n2 2\n255\n" + bytes(12))
    with pytest.raises(StereoDataError, match=r"bad\.pfm: not a PFM file"):
        read_pfm(bad_magic)
    header_only = tmp_path / "header.pfm"
    header_only.write_bytes(b"Pf\n2")
    with pytest.raises(StereoDataError, match=r"header\.pfm: truncated PFM header"):
        read_pfm(header_only)
    with pytest.raises(StereoDataError, match=r"missing\.pfm: cannot read"):
        read_pfm(tmp_path / "missing.pfm")


def test_kitti_png_round_trip_and_encoding(tmp_path):
    disparity = np.array([[0.0, 1.5, np.nan], [100.25, 255.99, -3.0]], np.float32)
    path = tmp_path / "d.png"
    write_kitti_disparity(path, disparity)
    raw = cv2.imread(str(path), cv2.IMREAD_UNCHANGED)
    assert raw.dtype == np.uint16
    np.testing.assert_array_equal(raw, [[0, 384, 0], [25664, 65533, 0]])  # round(d * 256), 0 = invalid
    decoded = read_kitti_disparity(path)
    expected = np.array([[np.nan, 1.5, np.nan], [100.25, 65533 / 256, np.nan]], np.float32)
    np.testing.assert_allclose(decoded, expected, equal_nan=True)


def test_kitti_png_rejects_8_bit_and_truncated_files(tmp_path):
    eight_bit = tmp_path / "eight.png"
    cv2.imwrite(str(eight_bit), np.zeros((4, 4), np.uint8))
    with pytest.raises(StereoDataError, match=r"eight\.png: expected a 1-channel 16-bit KITTI disparity PNG"):
        read_kitti_disparity(eight_bit)
    truncated = tmp_path / "cut.png"
    write_kitti_disparity(truncated, np.full((50, 60), 7.0))
    truncated.write_bytes(truncated.read_bytes()[:40])
    with pytest.raises(StereoDataError, match=r"cut\.png: unreadable or truncated"):
        read_kitti_disparity(truncated)


CALIB = """cam0=[3979.911 0 1244.772; 0 3979.911 1019.507; 0 0 1]
cam1=[3979.911 0 1369.115; 0 3979.911 1019.507; 0 0 1]
doffs=124.343
baseline=193.001
width=2964
height=1988
ndisp=270
isint=0
vmin=23
vmax=245
dyavg=0
dymax=0
"""


def test_middlebury_calib_fields_and_scaling(tmp_path):
    path = tmp_path / "calib.txt"
    path.write_text(CALIB)
    calib = StereoCalibration.from_middlebury(path)
    assert calib.focal == pytest.approx(3979.911)
    assert (calib.cx, calib.cy) == pytest.approx((1244.772, 1019.507))
    assert calib.doffs == pytest.approx(1369.115 - 1244.772)
    assert calib.baseline == pytest.approx(193.001)
    assert (calib.width, calib.height, calib.ndisp) == (2964, 1988, 270)
    quarter = calib.scaled(0.25)
    assert quarter.focal == pytest.approx(3979.911 / 4)
    assert (quarter.cx, quarter.cy) == pytest.approx((1244.772 / 4, 1019.507 / 4))
    assert quarter.doffs == pytest.approx((1369.115 - 1244.772) / 4)
    assert quarter.baseline == calib.baseline  # the cameras did not move
    assert (quarter.width, quarter.height, quarter.ndisp) == (741, 497, 68)  # ndisp rounds up


@pytest.mark.parametrize("edit, message", [
    (lambda text: text.replace("doffs=124.343", "doffs=abc"),
     r"calib\.txt:3:7: expected a number for 'doffs', got 'abc'"),
    (lambda text: text.replace("ndisp=270\n", ""), r"calib\.txt: calib\.txt lacks required field.*ndisp"),
    (lambda text: text.replace("cam1=[3979.911 0 1369.115; 0 3979.911 1019.507; 0 0 1]",
                               "cam1=[1 2; 3 4]"), r"calib\.txt:2:6: expected a 3 x 3 matrix"),
    (lambda text: text.replace("cam0=[3979.911", "cam0=[3979.911 1"), r"calib\.txt:1:6: malformed matrix"),
    (lambda text: text.replace("width=2964", "width 2964"), r"calib\.txt:5:1: expected key=value"),
    (lambda text: text.replace("baseline=193.001", "baseline=0"),
     r"calib\.txt: focal length and baseline must be positive"),
    (lambda text: "", r"calib\.txt: calib\.txt lacks required field\(s\) cam0, cam1, doffs"),
])
def test_middlebury_calib_errors_name_the_file(tmp_path, edit, message):
    path = tmp_path / "calib.txt"
    path.write_text(edit(CALIB))
    with pytest.raises(StereoDataError, match="^" + re.escape(f"{tmp_path}/") + message):
        StereoCalibration.from_middlebury(path)


def test_missing_middlebury_calib_is_named(tmp_path):
    absent = tmp_path / "absent.txt"
    with pytest.raises(StereoDataError, match="^" + re.escape(f"{absent}: no such Middlebury calib")):
        StereoCalibration.from_middlebury(absent)
    with pytest.raises(StereoDataError, match="no such Middlebury calib"):
        StereoCalibration.from_middlebury(tmp_path)  # a folder is not a calib.txt


@pytest.mark.parametrize("progressive", [0, 1])
def test_truncated_jpeg_is_refused_and_whole_ones_read(tmp_path, progressive):
    rng = np.random.default_rng(0)
    image = rng.integers(0, 256, (80, 120, 3), dtype=np.uint8)
    whole = tmp_path / "whole.jpg"
    cv2.imwrite(str(whole), image, [cv2.IMWRITE_JPEG_PROGRESSIVE, progressive])
    data = whole.read_bytes()
    assert read_rgb(whole).shape == (80, 120, 3)
    padded = tmp_path / "padded.jpg"
    padded.write_bytes(data + b"\x00" * 16 + b"trailing bytes")  # some cameras append data
    np.testing.assert_array_equal(read_rgb(padded), read_rgb(whole))
    for cut in (len(data) - 2, len(data) // 2, len(data) // 5):
        truncated = tmp_path / f"cut{cut}.jpg"
        truncated.write_bytes(data[:cut])
        with pytest.raises(StereoDataError, match=rf"cut{cut}\.jpg: truncated JPEG file"):
            read_rgb(truncated)
