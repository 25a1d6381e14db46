"""This machine's settings that ``import enoto`` applies: XLA's compilation cache
(``compilation_cache``), glibc's allocator (``allocator``), and the bfloat16 hint (``hardware``);
and the cores a process runs on, from which XLA sizes its thread pool (``cores``)."""
