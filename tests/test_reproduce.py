"""The paper-comparison driver: a second start resumes each run instead of starting over.

``train.run``'s own resume (same final metrics; a finished run does nothing more) is tested in
``tests/test_train.py``; here only the driver's choice, with ``run`` replaced by a recorder.
"""

import sys

from experiments import reproduce


def test_started_again_the_driver_resumes_every_run(tmp_path, monkeypatch):
    calls = []

    def fake_run(config, run_dir, resume=False, quiet=False):
        calls.append((config.algo, resume))
        (run_dir / "checkpoints").mkdir(parents=True, exist_ok=True)
        (run_dir / "metrics.csv").write_text(
            f"algo,seed,chunk,env_steps,eval_return\n{config.algo},0,1,100,-20.0\n"
        )
        return run_dir

    monkeypatch.setattr(reproduce, "run", fake_run)
    monkeypatch.setattr(reproduce, "plot_learning_curve", lambda *a, **k: None)
    argv = ["reproduce.py", "mpe", "--tasks", "cooperative_navigation", "--algos", "vdn,vdn_ignt"]
    monkeypatch.setattr(sys, "argv", [*argv, "--out", str(tmp_path)])
    reproduce.main()
    reproduce.main()
    assert calls == [
        ("vdn", False),
        ("vdn_ignt", False),
        ("vdn", True),
        ("vdn_ignt", True),
    ]
    merged = (tmp_path / "cooperative_navigation" / "all_metrics.csv").read_text()
    assert merged.count("\n") == 3  # header + one row per algorithm
