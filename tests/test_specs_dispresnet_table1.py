"""prototxt/dispresnet.prototxt against Table 1 of Pang et al. (ICCV 2017 workshops).

TABLE_1 is the paper's table, row by row: name, kernel, stride, channels in/out, input and
output downsampling factor, input. Two corrections from docs/conventions.md §3: conv3's input is conv2_1
(the paper prints conv_3_1), and where Table 1 feeds a coarser pr_s2_N into a finer concat
the net first upsamples it with a learned deconvolution whose top is pr_s2_N_up.
Table 1 names what each layer reads, not the order of a concat's channels: the spec follows
the CRL release there (docs/conventions.md §3), which RELEASE_ORDER pins.
"""

from pathlib import Path

import pytest

from crl.net import build_net, layer_table

SPEC = Path(__file__).resolve().parents[1] / "prototxt" / "dispresnet.prototxt"

TABLE_1 = [
    # name       kernel stride  in    out   in_res out_res input
    ("conv1",      5, 1,   13,   64,  1,  1,  "left+right+left_s+err+pr_s1"),
    ("conv2",      5, 2,   64,  128,  1,  2,  "conv1"),
    ("conv2_1",    3, 1,  128,  128,  2,  2,  "conv2"),
    ("conv3",      3, 2,  128,  256,  2,  4,  "conv2_1"),
    ("conv3_1",    3, 1,  256,  256,  4,  4,  "conv3"),
    ("conv4",      3, 2,  256,  512,  4,  8,  "conv3_1"),
    ("conv4_1",    3, 1,  512,  512,  8,  8,  "conv4"),
    ("conv5",      3, 2,  512, 1024,  8, 16,  "conv4_1"),
    ("conv5_1",    3, 1, 1024, 1024, 16, 16,  "conv5"),
    ("res_16",     3, 1, 1024,    1, 16, 16,  "conv5_1"),
    ("pr_s1_16", None, None, 1,   1,  1, 16,  "pr_s1"),
    ("pr_s2_16", None, None, 1,   1, 16, 16,  "pr_s1_16+res_16"),
    ("upconv4",    4, 2, 1024,  512, 16,  8,  "conv5_1"),
    ("iconv4",     3, 1, 1025,  512,  8,  8,  "upconv4+conv4_1+pr_s2_16"),
    ("res_8",      3, 1,  512,    1,  8,  8,  "iconv4"),
    ("pr_s1_8",  None, None, 1,   1,  1,  8,  "pr_s1"),
    ("pr_s2_8",  None, None, 1,   1,  8,  8,  "pr_s1_8+res_8"),
    ("upconv3",    4, 2,  512,  256,  8,  4,  "iconv4"),
    ("iconv3",     3, 1,  513,  256,  4,  4,  "upconv3+conv3_1+pr_s2_8"),
    ("res_4",      3, 1,  256,    1,  4,  4,  "iconv3"),
    ("pr_s1_4",  None, None, 1,   1,  1,  4,  "pr_s1"),
    ("pr_s2_4",  None, None, 1,   1,  4,  4,  "pr_s1_4+res_4"),
    ("upconv2",    4, 2,  256,  128,  4,  2,  "iconv3"),
    ("iconv2",     3, 1,  257,  128,  2,  2,  "upconv2+conv2_1+pr_s2_4"),
    ("res_2",      3, 1,  128,    1,  2,  2,  "iconv2"),
    ("pr_s1_2",  None, None, 1,   1,  1,  2,  "pr_s1"),
    ("pr_s2_2",  None, None, 1,   1,  2,  2,  "pr_s1_2+res_2"),
    ("upconv1",    4, 2,  128,   64,  2,  1,  "iconv2"),
    ("res_1",      5, 1,  129,    1,  1,  1,  "upconv1+conv1+pr_s2_2"),
    ("pr_s2",    None, None, 1,   1,  1,  1,  "pr_s1+res_1"),
]

# Layers the net has beyond Table 1's rows: input handling, activations, concats, the implicit
# prediction upsampling, and (TRAIN) the loss pyramid.
EXTRA_TYPES = {"DataAugmentation", "Warp", "Eltwise", "AbsVal", "Concat", "ReLU"}
UPSAMPLED = {f"pr_s2_{n}_up": f"pr_s2_{n}" for n in (16, 8, 4, 2)}
# The CRL release's concat orders: stage-1 disparity first in the stack; skip, upconvolution,
# upsampled prediction in the decoder.
RELEASE_ORDER = {
    "conv1": "pr_s1+left+right+left_s+err",
    "iconv4": "conv4_1+upconv4+pr_s2_16_up",
    "iconv3": "conv3_1+upconv3+pr_s2_8_up",
    "iconv2": "conv2_1+upconv2+pr_s2_4_up",
    "res_1": "conv1+upconv1+pr_s2_2_up",
}


def unordered(inputs):
    return "+".join(sorted(inputs.split("+")))


@pytest.fixture(scope="module")
def table():
    return layer_table(build_net(SPEC, "TEST"))


def test_layer_table_equals_table_1(table):
    rows = {row.name: row for row in table}
    produced = []
    for name, *_ in TABLE_1:
        row = rows[name]
        feeds = "+".join(UPSAMPLED.get(part, part) for part in row.input.split("+"))
        produced.append((row.name, row.kernel, row.stride, row.channels_in, row.channels_out,
                         row.in_res, row.out_res, unordered(feeds)))
    assert produced == [(*row[:-1], unordered(row[-1])) for row in TABLE_1]


def test_concats_are_in_the_release_order(table):
    rows = {row.name: row for row in table}
    assert {name: rows[name].input for name in RELEASE_ORDER} == RELEASE_ORDER


def test_table_1_rows_are_in_forward_order_and_nothing_else_is_learned(table):
    order = [row.name for row in table if row.name in dict((r[0], r) for r in TABLE_1)]
    assert order == [r[0] for r in TABLE_1]
    extra = [row for row in table if row.name not in {r[0] for r in TABLE_1}]
    for row in extra:
        if row.name in UPSAMPLED:   # the implicit 2x upsampling of pr_s2_N: 1 -> 1, k4 s2
            assert (row.type, row.kernel, row.stride, row.channels_in, row.channels_out) == \
                ("Deconvolution", 4, 2, 1, 1)
            assert row.out_res * 2 == row.in_res
        else:
            assert row.type in EXTRA_TYPES and row.params == 0
    assert {"left_s", "err", "stack"} <= {row.name for row in extra}


def conv_params(kernel, channels_in, channels_out):
    return kernel * kernel * channels_in * channels_out + channels_out


def test_total_parameter_count(table):
    from_table_1 = sum(conv_params(k, cin, cout) for _, k, _, cin, cout, *_ in TABLE_1 if k)
    upsampling = len(UPSAMPLED) * conv_params(4, 1, 1)
    assert from_table_1 == 36_321_118          # by hand: the 21 convolutions of Table 1
    assert sum(row.params for row in table) == from_table_1 + upsampling == 36_321_186
    net = build_net(SPEC, "TRAIN")
    assert sum(p.numel() for p in net.parameters()) == from_table_1 + upsampling


def test_train_phase_supervises_five_scales():
    net = build_net(SPEC, "TRAIN", input_shapes={name: (1, c, 128, 256) for name, c in
                                                 (("left", 3), ("right", 3), ("disp_gt", 1),
                                                  ("pr_s1", 1))})
    assert net.loss_weights == {"loss_s2_16": 0.2, "loss_s2_8": 0.2, "loss_s2_4": 0.2,
                                "loss_s2_2": 0.2, "loss_s2": 1.0}
    assert net.blob_shapes["disp_gt_16"] == (1, 1, 8, 16)
    assert net.disparity_blob == "pr_s2"
