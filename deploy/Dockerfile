# One image for every Clipwise role (web, workers, beat).
FROM python:3.11-slim-bookworm
RUN apt-get update && apt-get install -y --no-install-recommends libegl1 libopengl0 libgl1-mesa-dri && rm -rf /var/lib/apt/lists/*
WORKDIR /opt/clipwise
COPY requirements.lock .
RUN pip install --no-cache-dir -r requirements.lock
COPY . .
ENV MUJOCO_GL=egl DJANGO_SETTINGS_MODULE=config.settings.production
