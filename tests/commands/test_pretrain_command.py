"""`jetx pretrain`'s command: option checks, progress display and summary."""

from __future__ import annotations

import pytest

from jetx.commands.pretrain import pretrain_command
from jetx.errors import JetxError
from jetx.trainer.pets.dynamics import load_dynamics


@pytest.mark.parametrize(
    "kwargs, message",
    [
        ({"task": "loop"}, "unknown task"),
        ({"task": "chase", "transitions": 10}, "--transitions"),
        ({"task": "chase", "batch": 0}, "--batch"),
        ({"task": "chase", "steps": 0}, "--steps"),
        ({"task": "chase", "data": "x.csv"}, "--data"),
        ({"task": "chase", "max_minutes": -1.0}, "--max-minutes"),
    ],
)
def test_pretrain_command_rejects_bad_options(kwargs, message):
    with pytest.raises(JetxError, match=message):
        pretrain_command(**kwargs)


def test_pretrain_command_collects_trains_and_prints_a_summary(tmp_path, capsys):
    out, cache = tmp_path / "dyn.pt", tmp_path / "transitions.npz"
    summary = pretrain_command("follow", transitions=1000, steps=2, batch=64, out=out, data=cache)
    captured = capsys.readouterr()
    assert captured.out == summary + "\n"
    assert summary.startswith(f"wrote {out} (") and "2 steps" in summary and "10-step:" in summary
    assert "collecting follow transitions" in captured.err and "training dynamics ensemble" in captured.err
    assert "best val mse" in captured.err  # the bars' last state
    assert load_dynamics("follow", out).meta["n_train"] + load_dynamics("follow", out).meta["n_val"] == 1000
    # the cache is read the second time: no collecting bar
    pretrain_command("follow", transitions=1000, steps=1, batch=64, out=out, data=cache)
    assert "collecting" not in capsys.readouterr().err
