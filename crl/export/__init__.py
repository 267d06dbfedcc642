"""Export of CRL nets with their custom ops: TorchScript, torch.export and ONNX.

User docs: docs/export_and_speed.md.


    from crl.export import export_network, load
    export_network(cascade, "crl.pt2", size=(384, 1280))      # format from the suffix
    disparity = load("crl.pt2")(left, right)                 # load registers torch.ops.crl.*
"""

from crl.export.exporters import (FORMATS, FinalDisparity, check_size, export_model_file,
                                  export_network, format_for, load, to_exported_program,
                                  to_onnx, to_torchscript)

__all__ = ["FORMATS", "FinalDisparity", "check_size", "export_model_file", "export_network",
           "format_for", "load", "to_exported_program", "to_onnx", "to_torchscript"]
