# One motiond on every robot computer: the nodes labelled
#   kubectl label node <node> motion.example.com/robot-computer=true
# Each is a daemon of one fleet (its id is the node's name), all sharing
# the PostgreSQL of postgres.yaml (or a managed one) through the
# `motion-postgres` Secret's `url`. Robots link to the daemon on their own
# computer; a robot another daemon serves is refused with that daemon's
# address (the `motion-served-by` trailer). What to tune on these nodes
# for the RT threads: deploy/fleet/README.md.
apiVersion: apps/v1
kind: DaemonSet
metadata:
  name: motiond
  namespace: motion
  labels:
    app.kubernetes.io/name: motiond
    app.kubernetes.io/part-of: motion
spec:
  selector:
    matchLabels:
      app.kubernetes.io/name: motiond
  updateStrategy:
    type: RollingUpdate
    rollingUpdate:
      maxUnavailable: 1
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
      nodeSelector:
        motion.example.com/robot-computer: "true"
      # Robots on the computer's own network reach it at the node's
      # address, with no proxy in the real-time path.
      hostNetwork: true
      dnsPolicy: ClusterFirstWithHostNet
      terminationGracePeriodSeconds: 15
      automountServiceAccountToken: false
      enableServiceLinks: false
      securityContext:
        runAsNonRoot: true
        runAsUser: 10001
        runAsGroup: 10001
        seccompProfile:
          type: RuntimeDefault
      containers:
        - name: motiond
          image: motion/motiond:0.1.0
          imagePullPolicy: IfNotPresent
          args: ["--config", "/etc/motion/motiond.toml"]
          env:
            - name: NODE_NAME
              valueFrom:
                fieldRef:
                  fieldPath: spec.nodeName
            - name: NODE_IP
              valueFrom:
                fieldRef:
                  fieldPath: status.hostIP
            - name: MOTION_DATABASE
              valueFrom:
                secretKeyRef:
                  name: motion-postgres
                  key: url
            - name: MOTION_DAEMON_ID
              value: $(NODE_NAME)
            - name: MOTION_ADVERTISE
              value: http://$(NODE_IP):50051
            - name: MOTION_SIM_ROBOT
              value: sim-$(NODE_NAME)
            # The RT threads on the cores the CPU manager gives this
            # Guaranteed pod (see the README; with the static policy the
            # container's cpuset holds exactly them).
            - name: MOTION_RT_CPUS
              value: "1"
          ports:
            - name: grpc
              containerPort: 50051
              protocol: TCP
            - name: metrics
              containerPort: 9464
              protocol: TCP
          readinessProbe:
            grpc:
              port: 50051
            periodSeconds: 5
          livenessProbe:
            grpc:
              port: 50051
            periodSeconds: 10
            failureThreshold: 6
          # Guaranteed QoS with whole CPUs: under the kubelet's static CPU
          # manager policy the container gets exclusive cores.
          resources:
            requests:
              cpu: "2"
              memory: 1Gi
            limits:
              cpu: "2"
              memory: 1Gi
          securityContext:
            allowPrivilegeEscalation: false
            readOnlyRootFilesystem: true
            capabilities:
              drop: ["ALL"]
              # SCHED_FIFO for the session RT threads.
              add: ["SYS_NICE"]
          volumeMounts:
            - name: tmp
              mountPath: /tmp
      volumes:
        - name: tmp
          emptyDir: {}
