# Snakemake profile for Kubernetes, whose jobs share no filesystem: the
# tables travel through object storage (S3 here):
#
#   blindspots --data data snakefile --storage --program /usr/local/bin/blindspots --out Snakefile
#   snakemake -s Snakefile --profile profiles/kubernetes
#
# Needs, on the submitting host: snakemake, snakemake-executor-plugin-kubernetes
# and snakemake-storage-plugin-s3 (pip install snakemake==9.27.1
# snakemake-executor-plugin-kubernetes snakemake-storage-plugin-s3), a
# kubeconfig for the cluster, and credentials for the bucket (the
# AWS_ACCESS_KEY_ID and AWS_SECRET_ACCESS_KEY environment variables, or the
# storage-s3-access-key and -secret-key settings below).
#
# The job image must hold Python with snakemake and the S3 storage plugin
# (Snakemake installs the plugin in each job when it is missing), the
# blindspots binary at the path given to --program, and the study's config
# and the files it names at the absolute paths the Snakefile shows (bake
# them into the image, or mount them with kubernetes-persistent-volumes).
# Each job downloads the tables it reads and their records, runs its
# partition with --isolated, and uploads its tables and record; each rule
# asks for its threads and mem_mb from the stage's own estimate.
executor: kubernetes
jobs: 50
container-image: "registry.example.org/blindspots:latest"  # set yours
kubernetes-namespace: "default"
default-storage-provider: s3
default-storage-prefix: "s3://your-bucket/blindspots"  # set yours
shared-fs-usage: none
# storage-s3-endpoint-url: "https://s3.example.org"  # for a store other than AWS
latency-wait: 60
