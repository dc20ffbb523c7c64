"""Presenters: shape data read through the apps' selectors and services into what the templates show."""
