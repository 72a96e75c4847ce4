"""pickfirst trees package."""
