# The fleet's one PostgreSQL: a single-replica StatefulSet for a lab. In
# production use a managed PostgreSQL (or an operator with replicas and
# backups) and put its URL in the `motion-postgres` Secret; nothing else
# changes. The Secret is made by hand, never committed:
#
#   kubectl -n motion create secret generic motion-postgres \
#     --from-literal=password='…' \
#     --from-literal=url='postgres://motion:…@motion-postgres.motion.svc:5432/motion'
apiVersion: v1
kind: Service
metadata:
  name: motion-postgres
  namespace: motion
  labels:
    app.kubernetes.io/name: motion-postgres
    app.kubernetes.io/part-of: motion
spec:
  selector:
    app.kubernetes.io/name: motion-postgres
  ports:
    - name: postgres
      port: 5432
      targetPort: postgres
      protocol: TCP
---
apiVersion: apps/v1
kind: StatefulSet
metadata:
  name: motion-postgres
  namespace: motion
  labels:
    app.kubernetes.io/name: motion-postgres
    app.kubernetes.io/part-of: motion
spec:
  serviceName: motion-postgres
  replicas: 1
  selector:
    matchLabels:
      app.kubernetes.io/name: motion-postgres
  persistentVolumeClaimRetentionPolicy:
    whenDeleted: Retain
    whenScaled: Retain
  template:
    metadata:
      labels:
        app.kubernetes.io/name: motion-postgres
        app.kubernetes.io/part-of: motion
    spec:
      # Not on a robot computer: its disk writes and CPU stay off the RT
      # threads' cores.
      affinity:
        nodeAffinity:
          requiredDuringSchedulingIgnoredDuringExecution:
            nodeSelectorTerms:
              - matchExpressions:
                  - key: motion.example.com/robot-computer
                    operator: DoesNotExist
      containers:
        - name: postgres
          image: docker.io/library/postgres:15
          env:
            - name: POSTGRES_USER
              value: motion
            - name: POSTGRES_DB
              value: motion
            - name: POSTGRES_PASSWORD
              valueFrom:
                secretKeyRef:
                  name: motion-postgres
                  key: password
            - name: PGDATA
              value: /var/lib/postgresql/data/pgdata
          ports:
            - name: postgres
              containerPort: 5432
              protocol: TCP
          readinessProbe:
            exec:
              command: ["pg_isready", "-U", "motion", "-d", "motion"]
            periodSeconds: 5
          resources:
            requests:
              cpu: 500m
              memory: 512Mi
            limits:
              memory: 1Gi
          volumeMounts:
            - name: data
              mountPath: /var/lib/postgresql/data
  volumeClaimTemplates:
    - metadata:
        name: data
      spec:
        accessModes: ["ReadWriteOnce"]
        resources:
          requests:
            storage: 10Gi
