"""One run end to end: its schema (``config``), methods and presets (``methods``), the loops
(``training``, ``evaluation``, ``interrupts``), the pipeline (``experiment``), its output folder
(``folder``), checkpoints and the one migration of older files (``checkpoints``, ``migration``) and
the metrics it writes (``logger``)."""
