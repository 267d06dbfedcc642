"""`crl curves`: the validation rows of runs chained over their segments, plotted and listed."""

import csv

import pytest

from crl.cli import main


def write_val_log(folder, rows):
    folder.mkdir(parents=True)
    with open(folder / "val_log.csv", "w", newline="") as handle:
        writer = csv.writer(handle)
        writer.writerow(["iteration", "elapsed_s", "epe", "three_pe", "motorcycle_epe"])
        writer.writerows(rows)


def test_segments_chain_and_both_files_are_written(tmp_path):
    run = tmp_path / "run"
    write_val_log(run / "1_1S", [[100, 60.0, 9.0, 50.0, 5.0], [200, 120.0, 7.0, 40.0, 4.0]])
    write_val_log(run / "2_2S", [[50, 30.0, 6.5, 35.0, 3.5]])
    out, table = tmp_path / "curves.png", tmp_path / "curves.csv"
    assert main(["curves", "--run", f"a={run}", "--out", str(out), "--csv", str(table)]) == 0
    assert out.stat().st_size > 1000
    rows = list(csv.DictReader(open(table)))
    # The second segment's iterations and seconds continue from the first's last row.
    assert [(r["segment"], float(r["iteration"]), float(r["elapsed_s"])) for r in rows] == [
        ("1_1S", 100.0, 60.0), ("1_1S", 200.0, 120.0), ("2_2S", 250.0, 150.0)]
    assert {r["run"] for r in rows} == {"a"} and float(rows[-1]["motorcycle_epe"]) == 3.5


@pytest.mark.parametrize("run, message", [
    ("nolabel", "--run: expected LABEL=DIR, found 'nolabel'"),
    ("a=/no/such/folder", "--run a=/no/such/folder: /no/such/folder is not a folder"),
])
def test_bad_runs_are_one_line_errors(tmp_path, capsys, run, message):
    assert main(["curves", "--run", run, "--out", str(tmp_path / "c.png")]) == 2
    assert capsys.readouterr().err == f"crl curves: error: {message}\n"


def test_a_folder_without_logs_and_a_run_without_rows_are_refused(tmp_path, capsys):
    empty = tmp_path / "empty"
    empty.mkdir()
    assert main(["curves", "--run", f"e={empty}", "--out", str(tmp_path / "c.png")]) == 2
    assert "has no val_log.csv and no segment folders" in capsys.readouterr().err
    write_val_log(tmp_path / "blank", [])
    assert main(["curves", "--run", f"b={tmp_path / 'blank'}", "--out", str(tmp_path / "c.png")]) == 2
    assert capsys.readouterr().err == "crl curves: error: --run: no validation rows in b\n"
