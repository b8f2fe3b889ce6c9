"""questmaps objects / objects-import / frames / import on small inputs, and their bad-input errors."""

from __future__ import annotations

from typer.testing import CliRunner

from questmaps.cli import app


def test_objects_verbs_refuse_bad_input_with_one_line(tmp_path):
    runner = CliRunner()
    res = runner.invoke(app, ["objects", str(tmp_path / "nope"), "--out", str(tmp_path / "o.parquet")])
    assert res.exit_code == 2 and "nope" in res.output and "Traceback" not in res.output
    res = runner.invoke(app, ["objects-import", "boxes", str(tmp_path / "missing.csv"), "--out", str(tmp_path / "o.parquet")])
    assert res.exit_code == 2 and "box table not found" in res.output
    res = runner.invoke(app, ["objects-import", "magic", str(tmp_path), "--out", str(tmp_path / "o.parquet")])
    assert res.exit_code == 2 and "unknown object map kind" in res.output
    res = runner.invoke(app, ["import", "matterport3d", str(tmp_path), "--out", str(tmp_path / "scenes"),
                              "--annotations", str(tmp_path / "no-annotations")])
    assert res.exit_code == 2 and "door annotations folder not found" in res.output
    assert not (tmp_path / "scenes").exists()
    res = runner.invoke(app, ["frames", str(tmp_path)])
    assert res.exit_code == 2 and "not a scene folder" in res.output
    assert not (tmp_path / "o.parquet").exists()


def test_objects_import_of_a_box_table(tmp_path):
    from questmaps.objects.table import read_objects_table

    csv = tmp_path / "boxes.csv"
    csv.write_text("label,cx,cy,cz,sx,sy,sz\nchair,1,1,0.4,0.5,0.5,0.8\nbed,3,1,0.3,2,1.6,0.6\n")
    res = CliRunner().invoke(app, ["objects-import", "boxes", str(csv), "--out", str(tmp_path / "o.parquet")])
    assert res.exit_code == 0, res.output
    table = read_objects_table(tmp_path / "o.parquet")
    assert len(table) == 2 and sorted(table.frame["caption"]) == ["bed", "chair"]
