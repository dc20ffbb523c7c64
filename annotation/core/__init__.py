"""The shared kernel of annotation: errors, signals, job publishing; it imports no other project module."""
