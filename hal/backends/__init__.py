"""pickfirst hal/backends package."""
