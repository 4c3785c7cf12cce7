# Workers: stateless, scale freely (kubectl scale deployment evoadapt-worker --replicas=20).
apiVersion: apps/v1
kind: Deployment
metadata:
  name: evoadapt-worker
spec:
  replicas: 2
  selector:
    matchLabels:
      app: evoadapt-worker
  template:
    metadata:
      labels:
        app: evoadapt-worker
    spec:
      terminationGracePeriodSeconds: 30
      containers:
        - name: worker
          image: evoadapt:latest
          args: ["worker", "--coordinator", "http://evoadapt-coordinator:50051"]
          resources:
            requests:
              cpu: "2"
              memory: 256Mi
