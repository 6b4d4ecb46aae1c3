"""GraspZoo DataModules and dataset readers (real on-disk formats and synthetic generators)."""
