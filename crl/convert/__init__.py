"""Converting model files: layout-1 crl files to the current concat layout (`relayout`), and
the authors' Caffe releases (DispNetC, CRL) to crl model files for our specs (`release`)."""
