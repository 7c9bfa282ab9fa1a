"""Evaluation: the paper's demos as batched grids (demos, rollout), the metric definitions (metrics), Table 1
and figures (report), MP4 videos (video); ``suite`` runs them for policies (``policy``) and ``eval.py`` is
the command line (``cli``: the flags it shares with ``bench/eval_throughput.py``)."""
