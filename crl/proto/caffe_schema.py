"""The parts of caffe.proto that our layers read, as schemas (BVLC Caffe plus the layers of
the DispNet release, "dispflownet-release", and the CRL release, "crl-release").

Field names, types and defaults follow those caffe.proto files, so a prototxt that Caffe
accepts validates here. Blocks that Caffe defines but no layer of ours interprets are listed
in OPAQUE_BLOCKS: parsed, kept, not checked.
"""

from crl.proto.schema import (BOOL, FLOAT, INT, STRING, UINT, MessageSchema, enum, message, opt,
                              rep)

PHASES = ("TRAIN", "TEST")

BLOB_SHAPE = MessageSchema("BlobShape", {"dim": rep(INT)})

FILLER = MessageSchema("FillerParameter", {
    "type": opt(STRING, "constant"), "value": opt(FLOAT, 0.0), "min": opt(FLOAT, 0.0),
    "max": opt(FLOAT, 1.0), "mean": opt(FLOAT, 0.0), "std": opt(FLOAT, 1.0),
    "sparse": opt(INT, -1), "variance_norm": enum("FAN_IN", "FAN_IN", "FAN_OUT", "AVERAGE"),
})

PARAM_SPEC = MessageSchema("ParamSpec", {
    "name": opt(STRING, ""), "share_mode": enum("STRICT", "STRICT", "PERMISSIVE"),
    "lr_mult": opt(FLOAT, 1.0), "decay_mult": opt(FLOAT, 1.0),
})

NET_STATE_RULE = MessageSchema("NetStateRule", {
    "phase": enum(None, *PHASES), "min_level": opt(INT), "max_level": opt(INT),
    "stage": rep(STRING), "not_stage": rep(STRING),
})

NET_STATE = MessageSchema("NetState", {
    "phase": enum("TEST", *PHASES), "level": opt(INT, 0), "stage": rep(STRING),
})

_ENGINE = enum("DEFAULT", "DEFAULT", "CAFFE", "CUDNN")

CONVOLUTION = MessageSchema("ConvolutionParameter", {
    "num_output": opt(UINT), "bias_term": opt(BOOL, True),
    "pad": rep(UINT), "kernel_size": rep(UINT), "stride": rep(UINT), "dilation": rep(UINT),
    "pad_h": opt(UINT), "pad_w": opt(UINT), "kernel_h": opt(UINT), "kernel_w": opt(UINT),
    "stride_h": opt(UINT), "stride_w": opt(UINT), "group": opt(UINT, 1),
    "weight_filler": message(FILLER), "bias_filler": message(FILLER),
    "engine": _ENGINE, "axis": opt(INT, 1), "force_nd_im2col": opt(BOOL, False),
})

RELU = MessageSchema("ReLUParameter", {"negative_slope": opt(FLOAT, 0.0), "engine": _ENGINE})

CONCAT = MessageSchema("ConcatParameter", {"axis": opt(INT, 1), "concat_dim": opt(UINT)})

ELTWISE = MessageSchema("EltwiseParameter", {
    "operation": enum("SUM", "PROD", "SUM", "MAX"), "coeff": rep(FLOAT),
    "stable_prod_grad": opt(BOOL, True),
})

POWER = MessageSchema("PowerParameter", {
    "power": opt(FLOAT, 1.0), "scale": opt(FLOAT, 1.0), "shift": opt(FLOAT, 0.0),
})

SLICE = MessageSchema("SliceParameter", {
    "axis": opt(INT, 1), "slice_point": rep(UINT), "slice_dim": opt(UINT),
})

INPUT = MessageSchema("InputParameter", {"shape": message(BLOB_SHAPE, repeated=True)})

LOSS = MessageSchema("LossParameter", {
    "ignore_label": opt(INT), "normalization": enum("VALID", "FULL", "VALID", "BATCH_SIZE", "NONE"),
    "normalize": opt(BOOL),
})

# dispflownet-release caffe.proto: CorrelationParameter serves Correlation and Correlation1D.
CORRELATION = MessageSchema("CorrelationParameter", {
    "pad": opt(UINT, 0), "kernel_size": opt(UINT), "max_displacement": opt(UINT),
    "stride_1": opt(UINT, 1), "stride_2": opt(UINT, 1), "single_direction": opt(INT, 0),
    "do_abs": opt(BOOL, False), "correlation_type": enum("MULTIPLY", "MULTIPLY", "SUBTRACT"),
})

DOWNSAMPLE = MessageSchema("DownsampleParameter", {
    "top_height": opt(UINT, 0), "top_width": opt(UINT, 0),
})

RESAMPLE = MessageSchema("ResampleParameter", {
    "antialias": opt(BOOL, True), "width": opt(UINT), "height": opt(UINT),
    "type": enum("LINEAR", "NEAREST", "LINEAR", "CUBIC", "AREA"), "factor": opt(FLOAT, 1.0),
})

L1_LOSS = MessageSchema("L1LossParameter", {
    "l2_per_location": opt(BOOL, False), "l2_prescale_by_channels": opt(BOOL, False),
    "normalize_by_num_entries": opt(BOOL, False), "epsilon": opt(FLOAT, 1e-2),
    "plateau": opt(FLOAT, 0.0),
})

RANDOM_GENERATOR = MessageSchema("RandomGeneratorParameter", {
    "rand_type": opt(STRING, "uniform"), "exp": opt(BOOL, False), "mean": opt(FLOAT, 0.0),
    "spread": opt(FLOAT, 0.0), "prob": opt(FLOAT, 1.0), "apply_schedule": opt(BOOL, True),
    "discretize": opt(BOOL, False), "multiplier": opt(FLOAT, 1.0),
})

_RANDOM_FIELDS = (
    "mirror translate rotate zoom squeeze translate_x translate_y gamma brightness contrast color "
    "lmult_pow lmult_mult lmult_add sat_pow sat_mult sat_add col_pow col_mult col_add ladd_pow "
    "ladd_mult ladd_add col_rotate fog_amount fog_size motion_blur_angle motion_blur_size "
    "shadow_angle shadow_distance shadow_strength noise"
).split()

AUGMENTATION = MessageSchema("AugmentationParameter", {
    "crop_width": opt(UINT, 0), "crop_height": opt(UINT, 0), "write_augmented": opt(STRING, ""),
    "max_multiplier": opt(FLOAT, 255.0), "augment_during_test": opt(BOOL, False),
    "recompute_mean": opt(UINT, 0), "write_mean": opt(STRING, ""),
    "mean_per_pixel": opt(BOOL, True), "mean": rep(FLOAT), "mode": opt(STRING, "add"),
    "bottomwidth": opt(UINT, 0), "bottomheight": opt(UINT, 0), "num": opt(UINT, 0),
    "chromatic_eigvec": rep(FLOAT),
    **{name: message(RANDOM_GENERATOR) for name in _RANDOM_FIELDS},
})

COEFF_SCHEDULE = MessageSchema("CoeffScheduleParameter", {
    "half_life": opt(FLOAT, 1.0), "initial_coeff": opt(FLOAT, 1.0), "final_coeff": opt(FLOAT, 1.0),
})

# Parameter blocks our layers read, by field name in LayerParameter.
PARAM_BLOCKS = {
    "convolution_param": CONVOLUTION, "relu_param": RELU, "concat_param": CONCAT,
    "eltwise_param": ELTWISE, "power_param": POWER, "slice_param": SLICE, "input_param": INPUT,
    "loss_param": LOSS, "correlation_param": CORRELATION, "downsample_param": DOWNSAMPLE,
    "resample_param": RESAMPLE, "l1_loss_param": L1_LOSS, "augmentation_param": AUGMENTATION,
    "coeff_schedule_param": COEFF_SCHEDULE,
}

# Caffe blocks we accept unchecked so that other Caffe files parse (no layer of ours reads them).
OPAQUE_BLOCKS = (
    "transform_param accuracy_param argmax_param batch_norm_param bias_param clip_param "
    "contrastive_loss_param crop_param data_param dropout_param dummy_data_param elu_param "
    "embed_param exp_param flatten_param hdf5_data_param hdf5_output_param hinge_loss_param "
    "image_data_param infogain_loss_param inner_product_param log_param lrn_param "
    "memory_data_param mvn_param parameter_param pooling_param prelu_param python_param "
    "recurrent_param reduction_param reshape_param scale_param sigmoid_param softmax_param "
    "spp_param swish_param tanh_param threshold_param tile_param window_data_param "
    "flow_warp_param black_augmentation_param reader_param writer_param mean_param"
).split()

_LAYER_COMMON = {
    "name": opt(STRING, ""), "bottom": rep(STRING), "top": rep(STRING),
    "loss_weight": rep(FLOAT), "include": message(NET_STATE_RULE, repeated=True),
    "exclude": message(NET_STATE_RULE, repeated=True), "blobs": message(None, repeated=True),
    **{name: message(schema) for name, schema in PARAM_BLOCKS.items()},
    **{name: message(None) for name in OPAQUE_BLOCKS},
}

LAYER = MessageSchema("LayerParameter", {
    **_LAYER_COMMON, "type": opt(STRING, ""), "phase": enum(None, *PHASES),
    "param": message(PARAM_SPEC, repeated=True), "propagate_down": rep(BOOL),
})

# Caffe's legacy `layers { type: CONVOLUTION ... }` (V1LayerParameter): enum types, per-blob
# `blobs_lr` / `weight_decay` instead of ParamSpec, `param` as a list of sharing names.
V1_TYPES = {
    "ABSVAL": "AbsVal", "CONCAT": "Concat", "CONVOLUTION": "Convolution",
    "DECONVOLUTION": "Deconvolution", "ELTWISE": "Eltwise", "POWER": "Power", "RELU": "ReLU",
    "SILENCE": "Silence", "SLICE": "Slice", "EUCLIDEAN_LOSS": "EuclideanLoss",
    "POOLING": "Pooling", "SPLIT": "Split", "SOFTMAX": "Softmax", "DATA": "Data",
    "DUMMY_DATA": "DummyData", "INNER_PRODUCT": "InnerProduct", "DROPOUT": "Dropout",
    "IMAGE_DATA": "ImageData", "SIGMOID": "Sigmoid", "TANH": "TanH",
}

V1_LAYER = MessageSchema("V1LayerParameter", {
    **_LAYER_COMMON, "type": enum(None, *V1_TYPES), "param": rep(STRING),
    "blobs_lr": rep(FLOAT), "weight_decay": rep(FLOAT),
})

NET = MessageSchema("NetParameter", {
    "name": opt(STRING, ""), "layer": message(LAYER, repeated=True),
    "layers": message(V1_LAYER, repeated=True), "input": rep(STRING),
    "input_shape": message(BLOB_SHAPE, repeated=True), "input_dim": rep(INT),
    "force_backward": opt(BOOL, False), "state": message(NET_STATE), "debug_info": opt(BOOL, False),
})
