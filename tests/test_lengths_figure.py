
from objnav_data.cli.main import main


def test_lengths_png_real_train_val(robothor_dir, tmp_path, capsys):
    out = tmp_path / "lengths.png"
    assert main(["lengths", str(robothor_dir), "--splits", "train", "val", "--out", str(out)]) == 0
    import matplotlib.image

    img = matplotlib.image.imread(out)
    assert img.shape[0] > 500 and img.shape[1] > 800
    assert img[..., :3].std() > 0.05  # not blank
    text = capsys.readouterr().out
    assert "train: 108000 episodes" in text and "val: 1800 episodes" in text


def test_lengths_refuses_split_without_paths(robothor_dir, tmp_path, capsys):
    assert main(["lengths", str(robothor_dir), "--splits", "val", "test", "--out", str(tmp_path / "x.png")]) == 2
    assert "no shortest path lengths" in capsys.readouterr().err
