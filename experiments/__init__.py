"""The paper's experiments and the benchmarks, as scripts run from the repository root.

Run as a file (``python experiments/bench/envs.py``), a script would have its own folder first
on ``sys.path``, where ``experiments/bench/envs.py`` shadows the ``envs`` package and
``experiments`` itself is not importable; so each script, when run as a file, first puts the
repository root there instead::

    if __name__ == "__main__" and not __package__:
        sys.path[0] = str(Path(__file__).resolve().parents[2])
"""
