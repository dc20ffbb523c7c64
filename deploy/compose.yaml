# The production stack described as services (one image, several roles). Build: docker compose build.
# Every secret comes from clipwise.env (copy clipwise.env.example): nothing secret is written here.
# Certificates: CLIPWISE_CERTS_DIR (default /etc/letsencrypt) is mounted read-only into nginx.
# No disk is shared between roles: media live in the object store (MinIO here; AWS S3 or R2 work the
# same, docs/adr/0030-object-storage.md), so any role can run with more replicas or on other hosts
# (`docker compose up --scale render=4`).
name: clipwise
x-app: &app
  build: { context: .., dockerfile: deploy/Dockerfile }
  env_file: clipwise.env  # AWS_STORAGE_BUCKET_NAME, AWS_S3_ENDPOINT_URL=http://minio:9000, keys
  depends_on: [db, redis, minio-bucket]
services:
  db:
    image: postgres:15
    env_file: clipwise.env  # POSTGRES_USER, POSTGRES_PASSWORD, POSTGRES_DB
    volumes: [pgdata:/var/lib/postgresql/data]
  redis:
    image: redis:7
    env_file: clipwise.env  # REDIS_PASSWORD
    # A password (refusing to start without one) and an append-only file, so queued tasks survive
    # a restart. $$ leaves the variable to the container's shell.
    command:
      - sh
      - -c
      - >-
        : "$${REDIS_PASSWORD:?set REDIS_PASSWORD in clipwise.env}" &&
        exec redis-server --requirepass "$$REDIS_PASSWORD" --appendonly yes --appendfsync everysec --save ""
    volumes: [redisdata:/data]
  minio:  # the object store: a private bucket, reached by browsers only through presigned URLs
    image: minio/minio  # pin the RELEASE tag you have tested
    env_file: clipwise.env  # MINIO_ROOT_USER, MINIO_ROOT_PASSWORD
    command: server /data
    volumes: [miniodata:/data]
    expose: ["9000"]  # to the roles and to nginx (media-compose.conf); not published on the host
  minio-bucket:  # once: create the bucket, private (no anonymous access), then exit
    image: minio/mc
    env_file: clipwise.env
    depends_on: [minio]
    entrypoint:
      - sh
      - -c
      - >-
        until mc alias set store http://minio:9000 "$$MINIO_ROOT_USER" "$$MINIO_ROOT_PASSWORD"; do sleep 1; done &&
        mc mb --ignore-existing "store/$$AWS_STORAGE_BUCKET_NAME" &&
        mc anonymous set none "store/$$AWS_STORAGE_BUCKET_NAME"
  web:
    <<: *app
    command: sh -c "python manage.py migrate --noinput && python manage.py collectstatic --noinput && gunicorn config.wsgi -c deploy/gunicorn.conf.py --bind 0.0.0.0:8000"
    volumes: [static:/var/lib/clipwise/static]
    expose: ["8000"]  # to nginx on the compose network; not published on the host
  render:
    <<: *app
    command: celery -A config worker -Q render --concurrency=2 -n render@%h
  train:
    <<: *app
    command: celery -A config worker -Q train --concurrency=1 -n train@%h
  default:
    <<: *app
    command: celery -A config worker -Q default --concurrency=2 -n default@%h
  quality:  # its own queue: lease expiry on the default queue never waits behind a refresh
    <<: *app
    command: celery -A config worker -Q quality --concurrency=1 -n quality@%h
  beat:
    <<: *app
    command: celery -A config beat --schedule=/tmp/celerybeat-schedule
  nginx:
    image: nginx:1.27
    ports: ["80:80", "443:443", "8443:8443"]  # 8443: the object store for browsers (presigned URLs)
    volumes:
      - ./nginx/clipwise.conf:/etc/nginx/conf.d/default.conf:ro
      - ./nginx/upstream-compose.conf:/etc/nginx/conf.d/clipwise-upstream.conf:ro
      - ./nginx/media-compose.conf:/etc/nginx/conf.d/clipwise-media.conf:ro
      - ./nginx/security-headers.conf:/etc/nginx/snippets/clipwise-security-headers.conf:ro
      - ${CLIPWISE_CERTS_DIR:-/etc/letsencrypt}:/etc/letsencrypt:ro
      - static:/var/lib/clipwise/static:ro
    depends_on: [web, minio]
volumes: { pgdata: {}, redisdata: {}, miniodata: {}, static: {} }
