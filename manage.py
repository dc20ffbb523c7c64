#!/usr/bin/env python
"""Django's command-line utility for Clipwise."""

import os
import sys

#: Commands that only make sense on a developer's machine default to the demo's settings.
#: Everything else (migrate, collectstatic, createsuperuser, check --deploy, import_trajectory, ...)
#: defaults to production, so a server shell without the environment refuses instead of quietly
#: writing to the demo's SQLite under var/. `make demo`, systemd, compose and the Dockerfile set
#: DJANGO_SETTINGS_MODULE explicitly either way.
DEV_COMMANDS = frozenset({"runserver", "demo", "makemigrations", "shell", "test", "testserver", "help"})


def default_settings(argv: list[str]) -> str:
    """The settings module manage.py uses when DJANGO_SETTINGS_MODULE is not set."""
    command = argv[1] if len(argv) > 1 else "help"
    return "config.settings.dev" if command in DEV_COMMANDS or command.startswith("-") else "config.settings.production"


def main() -> None:
    """Run administrative tasks."""
    chosen = "DJANGO_SETTINGS_MODULE" not in os.environ
    os.environ.setdefault("DJANGO_SETTINGS_MODULE", default_settings(sys.argv))
    from django.core.exceptions import ImproperlyConfigured
    from django.core.management import execute_from_command_line

    if chosen and os.environ["DJANGO_SETTINGS_MODULE"] == "config.settings.production":
        from django.conf import settings

        try:
            settings.INSTALLED_APPS  # noqa: B018 (loads the settings, which may refuse)
        except ImproperlyConfigured as exc:
            sys.exit(
                f"{exc}\n\nDJANGO_SETTINGS_MODULE is not set, so `manage.py {sys.argv[1]}` used "
                "config.settings.production. For the demo's database run it with "
                "DJANGO_SETTINGS_MODULE=config.settings.dev (as `make demo` does)."
            )
    execute_from_command_line(sys.argv)


if __name__ == "__main__":
    main()
