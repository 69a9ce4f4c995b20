"""Reading and writing: configs, tables, checkpoints, atomic files, units."""
