"""Thresholds shared by training, the API and the pages, in a module without torch (the web imports it)."""

#: Held-out accuracy on decisive pairs above which a run's model is called usable.
USABLE_ACCURACY = 0.75
