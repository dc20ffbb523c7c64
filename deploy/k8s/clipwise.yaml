# Clipwise on Kubernetes: the smallest example. One image (deploy/Dockerfile), one Deployment per
# role, a Job for migrations. PostgreSQL, Redis (or RabbitMQ) and the S3-compatible object store are
# outside the cluster or in their own charts: nothing here keeps state, and no volume is shared
# between pods (docs/adr/0030-object-storage.md).
#
#   kubectl create namespace clipwise
#   kubectl -n clipwise create secret generic clipwise-env --from-env-file=deploy/clipwise.env
#   kubectl -n clipwise apply -f deploy/k8s/clipwise.yaml      # set the image first (CLIPWISE_IMAGE)
#   kubectl -n clipwise wait --for=condition=complete job/clipwise-migrate
#
# A new release: delete the finished Job, apply again (the Job migrates, then the Deployments roll).
# Every setting and secret comes from the Secret, as in compose (clipwise.env.example lists them).
# Sizing per role: docs/SCALING.md. GPU hosts for the train queue: see the train Deployment.
apiVersion: batch/v1
kind: Job
metadata: { name: clipwise-migrate, labels: { app: clipwise, role: migrate } }
spec:
  backoffLimit: 3
  template:
    metadata: { labels: { app: clipwise, role: migrate } }
    spec:
      restartPolicy: OnFailure
      containers:
        - name: migrate
          image: CLIPWISE_IMAGE
          command: ["python", "manage.py", "migrate", "--noinput"]
          envFrom: [{ secretRef: { name: clipwise-env } }]
---
apiVersion: apps/v1
kind: Deployment
metadata: { name: clipwise-web, labels: { app: clipwise, role: web } }
spec:
  replicas: 2  # stateless: sessions, caches and leases live in PostgreSQL and Redis
  selector: { matchLabels: { app: clipwise, role: web } }
  template:
    metadata: { labels: { app: clipwise, role: web } }
    spec:
      containers:
        - name: web
          image: CLIPWISE_IMAGE
          # Static files are collected into the pod and served by WhiteNoise (no shared volume).
          command: ["sh", "-c", "python manage.py collectstatic --noinput && exec gunicorn config.wsgi -c deploy/gunicorn.conf.py --bind 0.0.0.0:8000"]
          envFrom: [{ secretRef: { name: clipwise-env } }]
          ports: [{ containerPort: 8000, name: http }]
          # A TCP probe: an HTTP one would come from the pod's IP, which ALLOWED_HOSTS refuses.
          readinessProbe: { tcpSocket: { port: http }, periodSeconds: 5 }
          livenessProbe: { tcpSocket: { port: http }, periodSeconds: 20, failureThreshold: 3 }
          resources: { requests: { cpu: "1", memory: 1Gi }, limits: { memory: 2Gi } }
---
apiVersion: v1
kind: Service
metadata: { name: clipwise-web, labels: { app: clipwise, role: web } }
spec:
  selector: { app: clipwise, role: web }
  ports: [{ port: 80, targetPort: http, name: http }]
---
apiVersion: apps/v1
kind: Deployment
metadata: { name: clipwise-render, labels: { app: clipwise, role: render } }
spec:
  replicas: 2  # scale with the upload rate: about 2.7 clips per CPU-second
  selector: { matchLabels: { app: clipwise, role: render } }
  template:
    metadata: { labels: { app: clipwise, role: render } }
    spec:
      terminationGracePeriodSeconds: 120  # a clip in flight finishes; one killed is redelivered (acks late)
      containers:
        - name: render
          image: CLIPWISE_IMAGE
          command: ["celery", "-A", "config", "worker", "-Q", "render", "--concurrency=2", "-n", "render@%h"]
          envFrom: [{ secretRef: { name: clipwise-env } }]
          env: [{ name: MUJOCO_GL, value: egl }]
          resources: { requests: { cpu: "2", memory: 2Gi }, limits: { memory: 3Gi } }
---
apiVersion: apps/v1
kind: Deployment
metadata: { name: clipwise-train, labels: { app: clipwise, role: train } }
spec:
  replicas: 1
  selector: { matchLabels: { app: clipwise, role: train } }
  template:
    metadata: { labels: { app: clipwise, role: train } }
    spec:
      terminationGracePeriodSeconds: 60  # a killed run is taken over by the outbox sweep and resumes
      containers:
        - name: train
          image: CLIPWISE_IMAGE
          command: ["celery", "-A", "config", "worker", "-Q", "train", "--concurrency=1", "-n", "train@%h"]
          envFrom: [{ secretRef: { name: clipwise-env } }]
          # The same code uses CUDA when the host has it. On a GPU node pool, uncomment:
          #   resources: { limits: { nvidia.com/gpu: 1 } }
          # and add a nodeSelector or toleration for that pool (docs/OPERATIONS.md, GPU hosts).
          resources: { requests: { cpu: "2", memory: 4Gi }, limits: { memory: 8Gi } }
---
apiVersion: apps/v1
kind: Deployment
metadata: { name: clipwise-default, labels: { app: clipwise, role: default } }
spec:
  replicas: 1
  selector: { matchLabels: { app: clipwise, role: default } }
  template:
    metadata: { labels: { app: clipwise, role: default } }
    spec:
      containers:
        - name: default
          image: CLIPWISE_IMAGE
          command: ["celery", "-A", "config", "worker", "-Q", "default", "--concurrency=2", "-n", "default@%h"]
          envFrom: [{ secretRef: { name: clipwise-env } }]
          resources: { requests: { cpu: 500m, memory: 1Gi }, limits: { memory: 2Gi } }
---
apiVersion: apps/v1
kind: Deployment
metadata: { name: clipwise-quality, labels: { app: clipwise, role: quality } }
spec:
  replicas: 1  # one refresh per project at a time anyway; about 1 GB per concurrent refresh
  selector: { matchLabels: { app: clipwise, role: quality } }
  template:
    metadata: { labels: { app: clipwise, role: quality } }
    spec:
      containers:
        - name: quality
          image: CLIPWISE_IMAGE
          command: ["celery", "-A", "config", "worker", "-Q", "quality", "--concurrency=1", "-n", "quality@%h"]
          envFrom: [{ secretRef: { name: clipwise-env } }]
          resources: { requests: { cpu: "1", memory: 1Gi }, limits: { memory: 2Gi } }
---
apiVersion: apps/v1
kind: Deployment
metadata: { name: clipwise-beat, labels: { app: clipwise, role: beat } }
spec:
  replicas: 1  # exactly one scheduler: Recreate never runs two at once during a rollout
  strategy: { type: Recreate }
  selector: { matchLabels: { app: clipwise, role: beat } }
  template:
    metadata: { labels: { app: clipwise, role: beat } }
    spec:
      containers:
        - name: beat
          image: CLIPWISE_IMAGE
          command: ["celery", "-A", "config", "beat", "--schedule=/tmp/celerybeat-schedule"]
          envFrom: [{ secretRef: { name: clipwise-env } }]
          resources: { requests: { cpu: 100m, memory: 256Mi }, limits: { memory: 512Mi } }
