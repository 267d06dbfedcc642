"""Nets from prototxt specs: `build_net` (one net) and `build_cascade` (CRL's two stages)."""

from crl.net.builder import build_net
from crl.net.caffe_net import CaffeNet, ParamEntry, SetupEntry
from crl.net.cascade import Cascade, build_cascade
from crl.net.table import TableRow, format_table, layer_table

__all__ = ["CaffeNet", "Cascade", "ParamEntry", "SetupEntry", "TableRow", "build_cascade",
           "build_net", "format_table", "layer_table"]
