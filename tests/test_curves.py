"""Learning curves drawn from the runs' own per-epoch records."""

from __future__ import annotations

from pathlib import Path

from admbench.reports.curves import curves, plot_learning_curves
from admbench.training.metrics_log import MetricsLog


def _log(run: Path, stage: int, losses: list[float], val: list[float] | None = None) -> None:
    log = MetricsLog(run, stage, csv=False)
    for epoch, loss in enumerate(losses):
        row = {"epoch": epoch, "step": 10 * (epoch + 1), "loss": loss}
        if val is not None:
            row["val_minFDE"] = val[epoch]
        log.append(row)


def test_curves_are_each_stage_log_in_epoch_order(tmp_path: Path) -> None:
    _log(tmp_path / "adm", 1, [3.0, 2.0, 1.5])
    _log(tmp_path / "adm", 2, [0.9, 0.7])
    _log(tmp_path / "hivt", 1, [5.0, 4.0], val=[9.0, 8.0])
    found = curves({"ADM": tmp_path / "adm", "HiVT": tmp_path / "hivt", "none": tmp_path / "missing"})
    assert list(found) == ["ADM (stage 1)", "ADM (stage 2)", "HiVT (stage 1)"]
    assert [r["loss"] for r in found["ADM (stage 1)"]] == [3.0, 2.0, 1.5]
    assert [r["val_minFDE"] for r in found["HiVT (stage 1)"]] == [9.0, 8.0]


def test_plot_writes_a_png_only_when_a_run_logged(tmp_path: Path) -> None:
    png = tmp_path / "out" / "learning-curves.png"
    assert plot_learning_curves({"ADM": tmp_path / "nothing"}, png) is False and not png.exists()
    _log(tmp_path / "adm", 1, [3.0, 2.0], val=[7.0, 6.5])
    assert plot_learning_curves({"ADM": tmp_path / "adm"}, png) is True
    assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    assert [p.name for p in png.parent.iterdir()] == ["learning-curves.png"]  # no temporary left behind


def test_each_curve_gets_its_own_panel(tmp_path: Path) -> None:
    # losses of different objectives (here 0.5 and 200) must not share one axis
    _log(tmp_path / "adm", 1, [0.9, 0.5])
    _log(tmp_path / "adm", 2, [3.0, 2.5], val=[6.0, 5.0])
    _log(tmp_path / "hivt", 1, [3.0, 2.0])
    _log(tmp_path / "student", 2, [200.0, 100.0])
    png = tmp_path / "learning-curves.png"
    runs = {"ADM": tmp_path / "adm", "HiVT": tmp_path / "hivt", "student": tmp_path / "student"}
    assert plot_learning_curves(runs, png) is True
    import matplotlib.image

    height, width = matplotlib.image.imread(png).shape[:2]
    assert width > 1.5 * height  # 3 panels in a row, 4 curves: two rows of three, the last two hidden
    assert height > 500  # two rows of panels
