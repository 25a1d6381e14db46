"""Ensemble math: the vectorised networks (``networks``), the target rules of ``q: (N, B)``
(``targets``) and the uncertainty-driven pieces (``exploration``: SUNRISE's weights, UCB). They know no
learner and no loop."""
