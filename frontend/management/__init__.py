"""Management commands of the frontend app."""
