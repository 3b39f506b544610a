# motiond in Kubernetes: one pod, its SQLite database on a persistent
# volume. Exactly one replica: the database has one writer, and a second
# pod would be a second daemon with its own database and robots, not a
# replica of the first. Checked by
# `cargo test -p motion-server --test deploy_k8s` (Kubernetes' OpenAPI
# schemas through kubernetes-validate, and the ports, paths and users
# against deploy/Containerfile and the config).
apiVersion: apps/v1
kind: StatefulSet
metadata:
  name: motiond
  namespace: motion
  labels:
    app.kubernetes.io/name: motiond
    app.kubernetes.io/part-of: motion
spec:
  serviceName: motiond-headless
  replicas: 1
  selector:
    matchLabels:
      app.kubernetes.io/name: motiond
  updateStrategy:
    type: RollingUpdate
  # The database outlives the StatefulSet: deleting or scaling it down
  # keeps the claim (delete the PVC yourself to drop the data).
  persistentVolumeClaimRetentionPolicy:
    whenDeleted: Retain
    whenScaled: Retain
  template:
    metadata:
      labels:
        app.kubernetes.io/name: motiond
        app.kubernetes.io/part-of: motion
      annotations:
        prometheus.io/scrape: "true"
        prometheus.io/port: "9464"
        prometheus.io/path: /metrics
    spec:
      # SIGTERM holds every session smoothly and closes the database
      # (about 7 s at most, as under systemd's TimeoutStopSec=15).
      terminationGracePeriodSeconds: 15
      # motiond never calls the Kubernetes API.
      automountServiceAccountToken: false
      # No *_SERVICE_HOST/_PORT variables: nothing reads them, and the
      # MOTION_* namespace stays motiond's own.
      enableServiceLinks: false
      securityContext:
        runAsNonRoot: true
        runAsUser: 10001
        runAsGroup: 10001
        # The volume (and the Secret's files) belong to the image's group.
        fsGroup: 10001
        fsGroupChangePolicy: OnRootMismatch
        seccompProfile:
          type: RuntimeDefault
      containers:
        - name: motiond
          image: motion/motiond:0.1.0
          imagePullPolicy: IfNotPresent
          args: ["--config", "/etc/motion/motiond.toml"]
          env:
            # An admin token for `kubectl exec motiond-0 -- motionctl ...`
            # once one is bootstrapped and stored in this Secret
            # (deploy/README.md); motiond itself does not read it.
            - name: MOTION_TOKEN
              valueFrom:
                secretKeyRef:
                  name: motion-admin-token
                  key: token
                  optional: true
          ports:
            - name: grpc
              containerPort: 50051
              protocol: TCP
            - name: metrics
              containerPort: 9464
              protocol: TCP
          # Kubernetes' own gRPC probe calls grpc.health.v1.Health/Check
          # for the whole server (service ""), which needs no token. It
          # speaks plain HTTP/2: with TLS on, switch to the exec probe in
          # deploy/README.md ("TLS in Kubernetes").
          # Startup: migrations of a large database may take minutes; up
          # to 5 min before the liveness probe takes over.
          startupProbe:
            grpc:
              port: 50051
            periodSeconds: 2
            timeoutSeconds: 2
            failureThreshold: 150
          readinessProbe:
            grpc:
              port: 50051
            periodSeconds: 10
            timeoutSeconds: 2
            failureThreshold: 3
          # Restart only after a minute without an answer: a daemon busy
          # with fits still answers health from its async runtime, so a
          # silent one is wedged.
          livenessProbe:
            grpc:
              port: 50051
            periodSeconds: 10
            timeoutSeconds: 5
            failureThreshold: 6
          # Requests equal to limits with a whole number of CPUs: the
          # Guaranteed QoS class, which the kubelet's static CPU manager
          # policy turns into CPUs of its own for this container (what the
          # session RT threads need, deploy/README.md). Memory: two uploads
          # of up to 480 MB each (max_concurrent_uploads = 2), fits and
          # the simulated robot.
          resources:
            requests:
              cpu: "2"
              memory: 2Gi
            limits:
              cpu: "2"
              memory: 2Gi
          securityContext:
            runAsNonRoot: true
            allowPrivilegeEscalation: false
            readOnlyRootFilesystem: true
            # No capability at all, so no SCHED_FIFO either: the RT
            # threads run at normal priority and motiond logs a warning
            # once per session (deploy/README.md says what granting it
            # takes and why it is not the default).
            capabilities:
              drop: ["ALL"]
          volumeMounts:
            - name: data
              mountPath: /var/lib/motion
            - name: config
              mountPath: /etc/motion/motiond.toml
              subPath: motiond.toml
              readOnly: true
            - name: tls
              mountPath: /etc/motion/tls
              readOnly: true
            # SQLite's temporary files for large sorts; the root
            # filesystem is read-only.
            - name: tmp
              mountPath: /tmp
      volumes:
        - name: config
          configMap:
            name: motiond-config
        # TLS certificate and key (`kubectl create secret tls motiond-tls
        # --cert=... --key=...`), used once tls_cert/tls_key are set in
        # the ConfigMap; optional so that the pod starts without it.
        - name: tls
          secret:
            secretName: motiond-tls
            optional: true
            defaultMode: 0440
        - name: tmp
          emptyDir:
            sizeLimit: 256Mi
  volumeClaimTemplates:
    - metadata:
        name: data
        labels:
          app.kubernetes.io/name: motiond
      spec:
        accessModes: ["ReadWriteOnce"]
        # The cluster's default StorageClass; set storageClassName for
        # another. SQLite wants a local or block volume, not NFS (its
        # locks and WAL's shared memory are unreliable there).
        resources:
          requests:
            storage: 10Gi
