"""Bad input gives a one-line error and exit code 2, not a traceback."""

import pytest

from dcspose_train.cli import main


def _err(capsys, argv):
    rc = main(argv)
    full = capsys.readouterr().err
    assert rc == 2, full
    assert "Traceback" not in full, full
    # tqdm progress (carriage returns) may precede the message; the message is one line.
    err = full.replace("\r", "\n").strip().splitlines()[-1]
    assert err.startswith("dcspose_train: error: "), full
    assert full.rstrip().endswith(err) and full.count("dcspose_train: error") == 1, full
    return err


def test_missing_model_file(capsys, tmp_path, tiny_data):
    err = _err(capsys, ["quantize", "--model", str(tmp_path / "nope.onnx"), "--calib", str(tiny_data), "--out", str(tmp_path / "q.onnx")])
    assert "nope.onnx: model file missing" in err
    err = _err(capsys, ["compare", "--fp32", str(tmp_path / "a.onnx"), "--int8", str(tmp_path / "b.onnx"), "--data", str(tiny_data)])
    assert "a.onnx: model file missing" in err


def test_missing_or_bad_checkpoint(capsys, tmp_path):
    assert "checkpoint missing" in _err(capsys, ["export", "--checkpoint", str(tmp_path / "x.pt"), "--out", str(tmp_path / "m.onnx")])
    (tmp_path / "junk.pt").write_bytes(b"not a checkpoint")
    assert "not a dcspose_train checkpoint" in _err(capsys, ["export", "--checkpoint", str(tmp_path / "junk.pt"), "--out", str(tmp_path / "m.onnx")])


def test_empty_data_folder(capsys, tmp_path):
    (tmp_path / "empty").mkdir()
    err = _err(capsys, ["train", "--data", str(tmp_path / "empty"), "--out", str(tmp_path / "o")])
    assert "dataset.json: missing" in err


def test_corrupt_records(capsys, tmp_path, tiny_data):
    import shutil

    d = tmp_path / "d"
    shutil.copytree(tiny_data, d)
    (d / "queries.json").write_text('[{"id": 0, "obj_id": 1}]')
    assert "queries.json: record 0: bad or missing field" in _err(capsys, ["train", "--data", str(d), "--out", str(tmp_path / "o")])
    (d / "queries.json").write_text("[\n{oops")
    assert "bad JSON at line 2" in _err(capsys, ["train", "--data", str(d), "--out", str(tmp_path / "o")])


@pytest.mark.parametrize(
    "text, msg",
    [
        ('model = "resnet9000"\n', "model = 'resnet9000', expected one of"),
        ("learning_rate = 0.1\n", "unknown key 'learning_rate'"),
        ('batch_size = "eight"\n', "batch_size = 'eight' should be int"),
        ("batch_size = 1\n", "batch_size must be >= 2"),
        ("model = [\n", "bad TOML"),
    ],
)
def test_bad_config(capsys, tmp_path, tiny_data, text, msg):
    cfg = tmp_path / "c.toml"
    cfg.write_text(text)
    assert msg in _err(capsys, ["train", "--config", str(cfg), "--data", str(tiny_data), "--out", str(tmp_path / "o")])


def test_missing_config(capsys, tmp_path, tiny_data):
    assert "config file missing" in _err(capsys, ["train", "--config", str(tmp_path / "none.toml"), "--data", str(tiny_data), "--out", str(tmp_path / "o")])


def test_shipped_configs_validate():
    from pathlib import Path

    from dcspose_train import config

    files = sorted((Path(__file__).resolve().parents[1] / "configs").glob("*.toml"))
    assert len(files) >= 3
    for f in files:
        config.load(f)


def test_missing_template_mask(capsys, tmp_path, tiny_data):
    import shutil

    d = tmp_path / "d"
    shutil.copytree(tiny_data, d)
    (d / "templates" / "mask" / "000000.png").unlink()
    cfg = tmp_path / "c.toml"
    cfg.write_text("batch_size = 8\nepochs = 1\nmax_steps_per_epoch = 1\nmodel = \"rgb\"\n")
    err = _err(capsys, ["train", "--config", str(cfg), "--data", str(d), "--out", str(tmp_path / "o")])
    assert "000000.png: missing (templates need a mask)" in err
