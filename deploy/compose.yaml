# The production stack described as services (one image, several roles). Build: docker compose build.
name: clipwise
x-app: &app
  build: { context: .., dockerfile: deploy/Dockerfile }
  env_file: clipwise.env
  environment:
    DATABASE_URL: postgres://clipwise:clipwise@db:5432/clipwise
    CELERY_BROKER_URL: redis://redis:6379/0
  volumes: [media:/var/lib/clipwise/media]
  depends_on: [db, redis]
services:
  db:
    image: postgres:15
    environment: { POSTGRES_USER: clipwise, POSTGRES_PASSWORD: clipwise, POSTGRES_DB: clipwise }
    volumes: [pgdata:/var/lib/postgresql/data]
  redis:
    image: redis:7
    command: ["redis-server", "--save", "", "--appendonly", "no"]
  web:
    <<: *app
    command: sh -c "python manage.py migrate --noinput && python manage.py collectstatic --noinput && gunicorn config.wsgi -c deploy/gunicorn.conf.py --bind 0.0.0.0:8000"
    volumes: [media:/var/lib/clipwise/media, static:/var/lib/clipwise/static]
  render:
    <<: *app
    command: celery -A config worker -Q render --concurrency=2 -n render@%h
  train:
    <<: *app
    command: celery -A config worker -Q train --concurrency=1 -n train@%h
  default:
    <<: *app
    command: celery -A config worker -Q default --concurrency=2 -n default@%h
  beat:
    <<: *app
    command: celery -A config beat --schedule=/tmp/celerybeat-schedule
  nginx:
    image: nginx:1.27
    ports: ["80:80", "443:443"]
    volumes: [./nginx/clipwise.conf:/etc/nginx/conf.d/default.conf:ro, media:/var/lib/clipwise/media:ro, static:/var/lib/clipwise/static:ro]
    depends_on: [web]
volumes: { pgdata: {}, media: {}, static: {} }
