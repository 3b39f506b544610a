# motiond.toml for the StatefulSet, mounted at /etc/motion/motiond.toml.
# The same text as deploy/container/motiond.toml, the image's default
# (`cargo test -p motion-server --test deploy_k8s` checks that they agree
# and that it loads). motiond reads it at start: after a change,
# `kubectl -n motion rollout restart statefulset/motiond`.
apiVersion: v1
kind: ConfigMap
metadata:
  name: motiond-config
  namespace: motion
  labels:
    app.kubernetes.io/name: motiond
    app.kubernetes.io/part-of: motion
data:
  motiond.toml: |
    # motiond configuration inside the container image (deploy/Containerfile
    # copies it to /etc/motion/motiond.toml; the Kubernetes ConfigMap in
    # deploy/k8s/configmap.yaml carries the same text, checked by
    # `cargo test -p motion-server --test deploy_k8s`). Every key is
    # described in deploy/motiond.toml; only what differs for a container is
    # explained here. MOTION_* environment variables and flags override it.

    # All interfaces: the port is reached through the container runtime or a
    # Kubernetes Service, never on the host's loopback.
    listen = "0.0.0.0:50051"

    # Off loopback, calls need an API token. Written out rather than left to
    # the default: the container runs with open access only if an operator
    # changes this to `auth = "off"` and adds `insecure = true`. Health and
    # reflection need no token (the HEALTHCHECK and the probes use them).
    # Bootstrap the first admin token on the volume (deploy/README.md).
    auth = "required"

    # On the volume (VOLUME /var/lib/motion, a PersistentVolumeClaim in
    # Kubernetes); the user of the image (uid 10001) owns it.
    database = "/var/lib/motion/motiond.db"

    log_format = "json"

    max_message_bytes = 16777216
    max_samples = 5000000
    max_dofs = 256
    max_values = 60000000
    max_concurrent_fits = 2
    # Each upload holds up to max_values × 8 bytes (480 MB) until it commits:
    # two at once keep the container within its 2 GiB memory limit.
    max_concurrent_uploads = 2
    upload_idle_timeout_s = 30.0

    sim_robot = "sim"
    link_watchdog_s = 0.1

    # Longest stretch of a session a recording keeps, s (simulated robots are
    # always recorded: ~28 MB a minute for the 29-joint humanoid at 1 kHz).
    record_max_s = 600.0

    # No rt_cpus: which CPUs a container may use is decided by the runtime
    # (and, in Kubernetes, the CPU manager) at start, so a fixed CPU number
    # could name one outside the container's set, which motiond refuses.
    # The RT threads then run unpinned on the container's CPUs.

    # Prometheus metrics on their own port, all interfaces so that a scraper
    # outside the container reaches them. No access control: keep the port
    # on the cluster or monitoring network (deploy/README.md).
    metrics_listen = "0.0.0.0:9464"

    # TLS: with both keys the gRPC port serves only TLS. In Kubernetes the
    # Secret `motiond-tls` (type kubernetes.io/tls) is mounted at
    # /etc/motion/tls; switch the probes too when you turn this on
    # (deploy/README.md, "TLS in Kubernetes").
    # tls_cert = "/etc/motion/tls/tls.crt"
    # tls_key = "/etc/motion/tls/tls.key"
