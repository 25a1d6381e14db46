"""D4RL-style datasets made here: the locomotion recipe (``locomotion``: a SAC behaviour policy
trained, its checkpoints rolled out), D4RL's maze2d recipe on PointMaze (``maze``), and what each
file records of the software that made it (``provenance``)."""
