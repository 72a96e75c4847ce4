"""pickfirst sim/devices package."""
