"""The online phase's data: the column buffer and ``Replay``, the loop's one interface to a learner's
data (``buffer``), and Balanced Replay's prioritised sampler (``balanced``)."""
