"""pickfirst hal package."""
