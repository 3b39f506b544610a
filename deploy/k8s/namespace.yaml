# The namespace of motiond. Pod Security admission enforces the
# "restricted" profile: non-root, no privilege escalation, every
# capability dropped, the runtime's seccomp profile. (Real-time
# scheduling needs CAP_SYS_NICE, which this profile forbids: see
# deploy/README.md, "Real time in Kubernetes".)
apiVersion: v1
kind: Namespace
metadata:
  name: motion
  labels:
    app.kubernetes.io/part-of: motion
    pod-security.kubernetes.io/enforce: restricted
    pod-security.kubernetes.io/warn: restricted
