"""pickfirst executive package."""
