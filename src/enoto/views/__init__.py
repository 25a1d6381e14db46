"""What a run's or a grid's records look like: learning curves and score tables (``plotting``),
the online states against the dataset's (``state_coverage``), evaluation videos (``video``) and the
aggregates over runs as rliable computes them (``aggregates``)."""
