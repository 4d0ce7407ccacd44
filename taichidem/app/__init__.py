"""Applications: command line, config loading and the viser viewer (imported lazily)."""
