# Clipwise: `make demo` runs the demo on embedded defaults, `make test` runs the whole suite.
PYTHON ?= $(shell command -v python3.11 || command -v python3)
VENV ?= .venv
BIN := $(VENV)/bin
LOCK := requirements.lock
STAMP := $(VENV)/.installed-$(shell sha256sum $(LOCK) | cut -c1-16)
SUDO := $(shell [ "$$(id -u)" = 0 ] || echo sudo)
# Debian packages: MuJoCo's offscreen rendering without a GPU (Mesa llvmpipe over EGL) ...
DEB_RENDER := libegl1 libopengl0 libgl1-mesa-dri
# ... and Chromium for the browser tests.
DEB_TEST := chromium fonts-dejavu-core
PYTEST_ARGS ?=
# Which tests `make test-distributed` runs again on S3 and RabbitMQ (pytest -m).
DISTRIBUTED_MARK ?= worker or browser
DISTRIBUTED_ARGS ?=
export MUJOCO_GL ?= egl

.PHONY: demo test test-distributed lint format schema venv system-deps test-deps lock clean-demo

demo: venv system-deps  ## Build the demo project, render its clips, serve http://127.0.0.1:8000
	DJANGO_SETTINGS_MODULE=config.settings.dev $(BIN)/python manage.py demo

test: venv system-deps test-deps  ## The whole suite on PostgreSQL and Redis, with a real Celery worker
	DJANGO_SETTINGS_MODULE=config.settings.test $(BIN)/python -m pytest $(PYTEST_ARGS)

test-distributed: venv system-deps test-deps  ## The worker and browser tests again: media on S3 (moto), RabbitMQ, no shared disk
	DJANGO_SETTINGS_MODULE=config.settings.test $(BIN)/python tests/distributed.py -m "$(DISTRIBUTED_MARK)" $(DISTRIBUTED_ARGS) $(PYTEST_ARGS)

lint: venv  ## ruff, and the import contracts of docs/ARCHITECTURE.md (pyproject.toml [tool.importlinter])
	$(BIN)/ruff check .
	$(BIN)/ruff format --check .
	PYTHONPATH=. $(BIN)/lint-imports

schema:  ## Regenerate docs/openapi.yaml from the code (a test checks it is current)
	DJANGO_SETTINGS_MODULE=config.settings.dev $(BIN)/python manage.py spectacular --validate --fail-on-warn --file docs/openapi.yaml

format:
	$(BIN)/ruff format .
	$(BIN)/ruff check --fix .

venv: $(STAMP)

$(STAMP): $(LOCK)
	@test -x $(BIN)/python || $(PYTHON) -m venv $(VENV)
	$(BIN)/python -m pip install -q --upgrade pip
	$(BIN)/python -m pip install -q -r $(LOCK)
	@rm -f $(VENV)/.installed-*
	@touch $@

system-deps:
	@missing=$$(for p in $(DEB_RENDER); do dpkg -s $$p >/dev/null 2>&1 || echo $$p; done); \
	if [ -n "$$missing" ]; then echo "Installing Debian packages: $$missing"; \
	  $(SUDO) apt-get update -q && $(SUDO) apt-get install -y -q $$missing; fi

test-deps:  ## Chromium from Debian, npm (the machine's or Debian's), then axe-core (tests/e2e/package-lock.json) for the accessibility test
	@missing=$$(for p in $(DEB_TEST); do dpkg -s $$p >/dev/null 2>&1 || echo $$p; done); \
	if [ -n "$$missing" ]; then echo "Installing Debian packages: $$missing"; \
	  $(SUDO) apt-get update -q && $(SUDO) apt-get install -y -q $$missing; fi
	@# npm: the machine's own (NodeSource's nodejs carries it and conflicts with Debian's npm), else Debian's
	@command -v npm >/dev/null || { $(SUDO) apt-get update -q && $(SUDO) apt-get install -y -q npm; }
	@test -f tests/e2e/node_modules/axe-core/axe.min.js || (cd tests/e2e && npm ci --no-audit --no-fund)

lock:  ## Re-resolve requirements.in into requirements.lock
	rm -rf /tmp/clipwise-lock && $(PYTHON) -m venv /tmp/clipwise-lock
	/tmp/clipwise-lock/bin/pip install -q --upgrade pip && /tmp/clipwise-lock/bin/pip install -q -r requirements.in
	/tmp/clipwise-lock/bin/pip freeze --exclude-editable | grep -v '^pip==' > $(LOCK)

clean-demo:  ## Forget the demo's database, broker and media (var/)
	rm -rf var/clipwise.sqlite3 var/broker var/media var/demo-credentials.json var/worker.log
