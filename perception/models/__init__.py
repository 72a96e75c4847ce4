"""Trained model files shipped with pickfirst (docs/recognition-nets.md says how each was made)."""
