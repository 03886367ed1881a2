"""Progress of long loops: a line every interval in a log (done, rate, time left), a heartbeat for
steps that report nothing, and the training loop's lines when stderr is not a terminal."""

from __future__ import annotations

import io
import time
from pathlib import Path

import pytest

from admbench.core import progress
from admbench.core.progress import Heartbeat, LineProgress, fmt_duration, progress_bar


class _Clock:
    def __init__(self) -> None:
        self.t = 100.0

    def __call__(self) -> float:
        return self.t


def test_line_progress_reports_done_rate_and_time_left_once_an_interval() -> None:
    clock, out = _Clock(), io.StringIO()
    bar = LineProgress(132, "adm stage 2", unit="step", interval=10.0, stream=out, clock=clock)
    for _ in range(4):  # 4 steps in 8 s: no line yet
        clock.t += 2.0
        bar.update()
    assert out.getvalue() == ""
    clock.t += 2.0
    bar.set_postfix(loss="0.1234")
    bar.update()  # 5 steps in 10 s: 0.5 steps/s, 127 left: about 4.2 min
    assert out.getvalue().splitlines() == ["adm stage 2: 5/132 steps (4%), 0.50 steps/s, about 4.2 min left, "
                                           "loss 0.1234"]
    clock.t += 1.0
    bar.update()  # within the interval: quiet
    assert len(out.getvalue().splitlines()) == 1
    bar.close()  # a loop that reported says where it ended
    assert out.getvalue().splitlines()[-1].startswith("adm stage 2: 6/132 steps (5%)")


def test_line_progress_of_a_short_loop_stays_quiet_and_a_resumed_one_counts_from_its_start() -> None:
    clock, out = _Clock(), io.StringIO()
    with LineProgress(10, "eval val", interval=10.0, stream=out, clock=clock) as bar:
        bar.update(10)
    assert out.getvalue() == ""
    bar = LineProgress(100, "hivt stage 1", unit="step", initial=50, interval=10.0, stream=out, clock=clock)
    clock.t += 10.0
    bar.update(10)  # 10 steps in 10 s since the resume, 40 left
    assert out.getvalue().startswith("hivt stage 1: 60/100 steps (60%), 1.00 steps/s, about 40 s left")


def test_progress_bar_off_a_terminal_is_a_line_progress(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setattr("sys.stderr", io.StringIO())  # not a TTY
    assert isinstance(progress_bar(5, "x"), LineProgress)
    assert not isinstance(progress_bar(5, "x", show=False), LineProgress)


def test_fmt_duration() -> None:
    assert [fmt_duration(s) for s in (42, 210, 7200)] == ["42 s", "3.5 min", "2.0 h"]


def test_heartbeat_speaks_every_interval_unless_a_loop_reported() -> None:
    said: list[str] = []
    with Heartbeat("table accuracy", said.append, interval=0.2):
        time.sleep(0.75)
    assert len(said) >= 2 and all(s.startswith("[table accuracy] running for ") for s in said)
    quiet: list[str] = []
    with Heartbeat("train hivt", quiet.append, interval=0.3):
        for _ in range(8):  # a loop reporting every 0.1 s leaves the heartbeat nothing to say
            progress._reported()
            time.sleep(0.1)
    assert quiet == []


def test_heartbeat_leaves_no_silence_longer_than_its_interval() -> None:
    times: list[float] = []
    start = time.monotonic()
    with Heartbeat("table robustness", lambda _: times.append(time.monotonic()), interval=0.8):
        time.sleep(4.2)
    gaps = [b - a for a, b in zip([start, *times], times)]
    assert len(times) >= 4 and max(gaps) <= 0.8 + 0.1  # the interval, with scheduling slack


def test_heartbeat_counts_the_scenes_forecast_meanwhile() -> None:
    said: list[str] = []
    with Heartbeat("table ablation", said.append, interval=0.2):
        for _ in range(5):
            progress.count_scenes(32)  # what inference.predict does after each batch
            time.sleep(0.1)
    import re

    counts = [int(re.search(r", (\d+) scenes forecast \([0-9.]+ scenes/s\)", line).group(1)) for line in said]
    assert counts and all(0 < c <= 160 and c % 32 == 0 for c in counts) and counts == sorted(counts)


def test_heartbeat_says_the_time_left_when_the_duration_is_known() -> None:
    said: list[str] = []
    with Heartbeat("render", said.append, interval=0.2, expected_s=60.0):
        time.sleep(0.5)
    assert said and "left (predicted 60 s)" in said[0]


def test_pipeline_steps_beat_while_they_run(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    from admbench.pipeline.runner import _Steps

    monkeypatch.setattr(progress, "INTERVAL_S", 0.2)
    said: list[str] = []
    _Steps(tmp_path, resume=True, log=said.append).run("table robustness", [tmp_path / "t.md"],
                                                        lambda: time.sleep(0.7) or {})
    assert said[0] == "[table robustness] ..." and said[-1].startswith("[table robustness] done in")
    assert any(s.startswith("[table robustness] running for") for s in said[1:-1])


def test_training_writes_progress_lines_when_not_on_a_terminal(tmp_path: Path, monkeypatch: pytest.MonkeyPatch,
                                                               capsys: pytest.CaptureFixture[str]) -> None:
    import admbench.models.checkpoint as ckpt
    from admbench.training import train
    from tests.helpers.train import FAKE_ZOO, MemoryLoader, make_scenes

    monkeypatch.setattr(ckpt, "_zoo", lambda: FAKE_ZOO)
    monkeypatch.setattr(progress, "INTERVAL_S", 0.0)  # every step reports
    train(None, tmp_path / "run", stage=1, model="tiny", config={"epochs": 1, "num_threads": 1},
          train_loader=MemoryLoader(make_scenes(6, seed=0), batch_size=2, seed=5))
    lines = [ln for ln in capsys.readouterr().err.splitlines() if ln.startswith("tiny stage 1: ")]
    assert lines[0].startswith("tiny stage 1: 1/3 steps (33%), ") and "steps/s" in lines[0]
    assert any(ln.startswith("tiny stage 1: 3/3 steps (100%)") for ln in lines)
