"""Looking at runs: Rerun recordings and report plots."""
