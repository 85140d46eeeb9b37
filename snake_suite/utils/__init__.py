"""Small helpers every layer may use: atomic files, locks and timing."""
