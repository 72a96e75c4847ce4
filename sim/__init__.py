"""pickfirst sim package."""
