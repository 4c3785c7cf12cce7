# The coordinator: one replica (it owns the SQLite file), its database on a persistent volume.
apiVersion: v1
kind: Service
metadata:
  name: evoadapt-coordinator
spec:
  selector:
    app: evoadapt-coordinator
  ports:
    - name: grpc
      port: 50051
      targetPort: 50051
---
apiVersion: apps/v1
kind: StatefulSet
metadata:
  name: evoadapt-coordinator
spec:
  serviceName: evoadapt-coordinator
  replicas: 1
  selector:
    matchLabels:
      app: evoadapt-coordinator
  template:
    metadata:
      labels:
        app: evoadapt-coordinator
    spec:
      terminationGracePeriodSeconds: 30
      securityContext:
        fsGroup: 10001
      containers:
        - name: coordinator
          image: evoadapt:latest
          args: ["coordinator", "--db", "/data/evoadapt.db", "--listen", "0.0.0.0:50051"]
          ports:
            - containerPort: 50051
              name: grpc
          readinessProbe:
            grpc:
              port: 50051
            periodSeconds: 10
          livenessProbe:
            grpc:
              port: 50051
            periodSeconds: 20
          volumeMounts:
            - name: data
              mountPath: /data
  volumeClaimTemplates:
    - metadata:
        name: data
      spec:
        accessModes: ["ReadWriteOnce"]
        resources:
          requests:
            storage: 5Gi
