"""Convert model files: a layout-1 crl file to the specs' concat layout (--relayout), a model
to a wider spec of the same nets with the same outputs (--widen), or an
authors' Caffe release (the CRL release, DispNetC from dispflownet-release) to a crl model
file for our specs (--prototxt DEPLOY --caffemodel FILE --output OUT.pt).

What was recognised is printed first: the net, each stage with its learned layers mapped, the
layers without weights, the image means and the caffemodel layers left out. A file that is not
exactly one release (a layer it cannot map, one it lacks) is refused, naming them.

A converted release runs with `crl infer --checkpoint OUT.pt` and starts a training
schedule with `tools/train.sh ... --weights OUT.pt` (the command printed names the specs).
"""

HELP = "convert model files (concat layout, the authors' Caffe releases)"
EPILOG = """examples:
  crl convert --relayout old_model.pt model.pt
  crl convert --widen crl/models/default.pt wide.pt --net1 prototxt/narrow/dispfulnet_w2.prototxt
  crl convert --prototxt deploy.prototxt --caffemodel crl.caffemodel --output crl_release.pt
  crl infer --left im0.png --right im1.png --checkpoint crl_release.pt
"""


def add_arguments(parser):
    parser.add_argument("--relayout", nargs=2, metavar=("OLD", "NEW"),
                        help="rewrite a layout-1 crl model file or checkpoint in the specs' layout")
    parser.add_argument("--widen", nargs=2, metavar=("MODEL", "WIDE"),
                        help="copy a model ('default': the shipped one) into the wider specs "
                             "--net1 (and --net2): the same outputs, the new channels free to "
                             "learn when trained on")
    parser.add_argument("--net1", help="with --widen: the wider stage-1 spec (default: keep)")
    parser.add_argument("--net2", help="with --widen: the wider stage-2 spec (default: keep)")
    parser.add_argument("--prototxt", help="a release's deploy prototxt (or deploy.tpl.prototxt)")
    parser.add_argument("--caffemodel", help="the release's weights")
    parser.add_argument("--output", help="the crl model file to write (with --prototxt)")


def run(args):
    from crl.cli.outputs import check_output_file

    release_args = [args.prototxt, args.caffemodel, args.output]
    if args.widen:
        return widen(args, release_args)
    if args.net1 or args.net2:
        raise ValueError("--net1 / --net2 go with --widen")
    if args.relayout and any(release_args):
        raise ValueError("--relayout converts a crl file; --prototxt / --caffemodel / --output a "
                         "release: give one or the other")
    if args.relayout:
        from crl.convert.relayout import relayout_file

        source, destination = args.relayout
        check_output_file(destination, "NEW")
        print(f"wrote {relayout_file(source, destination)} (concat layout 2)")
        return 0
    if not all(release_args):
        raise ValueError("give --relayout OLD NEW, or all of --prototxt, --caffemodel and --output")
    return convert_release_files(args.prototxt, args.caffemodel, check_output_file(args.output))


def widen(args, release_args):
    from crl.cli.outputs import check_output_file
    from crl.convert.widen import widen_file
    from crl.models import resolve_model

    if args.relayout or any(release_args):
        raise ValueError("--widen converts one crl model file: give it without --relayout, "
                         "--prototxt, --caffemodel or --output")
    if not (args.net1 or args.net2):
        raise ValueError("--widen needs --net1 and/or --net2: the wider spec(s) to copy into")
    source, destination = args.widen
    source = resolve_model(source, "--widen")
    check_output_file(destination, "WIDE")
    written = widen_file(source, destination, [args.net1, args.net2])
    print(f"wrote {written} (same outputs as {source}; train it on to use the new channels)")
    return 0


def convert_release_files(prototxt, caffemodel, output):
    from crl.convert.release import PROTOTXT, convert_release
    from crl.io.model_file import atomic_torch_save

    payload, report = convert_release(prototxt, caffemodel)
    print("\n".join(report.lines()))
    atomic_torch_save(payload, output)
    specs = [name.split(":", 1)[1] for name in payload["spec_text"]]
    print(f"wrote {output}: {report.release.title} as {' + '.join(specs)}")
    files = [PROTOTXT / f"{name}.prototxt" for name in specs]
    if all(path.is_file() and path.read_text() == text
           for path, text in zip(files, payload["spec_text"].values())):
        nets = " ".join(f"--net{i + 1} {path.relative_to(PROTOTXT.parent)}"
                        for i, path in enumerate(files))
        segment = "0K" if len(files) == 2 else "1K"
        print(f"fine-tune with: tools/train.sh {segment} --weights {output} {nets} --data K=DIR")
    return 0
