"""The commands' work: output folders, expectations and check, sweeps, compare, bench."""
