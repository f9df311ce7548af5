"""rotenv.io.records: folders and files that hold no records are one clear line from ``rotenv report``."""
from __future__ import annotations

from helpers import one_error_line, run_main


# ------------------------------------------------------------------------------------------- bad inputs
def test_folders_and_files_without_records_are_one_clear_line(tmp_path, capsys):
    (tmp_path / "empty").mkdir()
    (tmp_path / "other").mkdir()
    (tmp_path / "other" / "notes.txt").write_text("x")
    (tmp_path / "garbage").mkdir()
    (tmp_path / "garbage" / "records.csv").write_bytes(b"hello\x00\xff world\n\x01\x02")
    (tmp_path / "columns").mkdir()
    (tmp_path / "columns" / "records.csv").write_text("a,b,c\n1,2,3\n")
    (tmp_path / "zero").mkdir()
    (tmp_path / "zero" / "records.csv").write_bytes(b"")
    (tmp_path / "pq").mkdir()
    (tmp_path / "pq" / "records.parquet").write_bytes(b"PAR1 not really")
    (tmp_path / "file.txt").write_text("x")
    out = tmp_path / "rep"
    cases = [("empty", ["no records in", "it is empty"]),
             ("other", ["no records in", "notes.txt"]),
             ("garbage", ["records.csv: not readable as a CSV table of records"]),
             ("columns", ["not rotenv records: missing column(s)", "axis", "columns found: a, b, c"]),
             ("columns/records.csv", ["columns found: a, b, c"]),
             ("zero", ["not readable as a CSV table", "0 bytes"]),
             ("pq", ["not readable as a Parquet table"]),
             ("file.txt", ["is not a records file", ".txt"]),
             ("missing", ["no such file or folder"])]
    for name, fragments in cases:
        rc, _, err = run_main(["report", tmp_path / name, "--out", out], capsys)
        assert rc == 2, name
        line = one_error_line(err, "report")
        for f in fragments:
            assert f in line, (name, f, line)
    assert not out.exists()  # nothing written by any of them
