# Snakemake profile for any cluster without a shared filesystem, through
# object storage (S3): combine it with an executor, e.g. SLURM nodes that
# share no disk with the submitting host:
#
#   blindspots --data data snakefile --storage --out Snakefile
#   snakemake -s Snakefile --profile profiles/s3 --executor slurm
#
# Needs snakemake and snakemake-storage-plugin-s3 on the submitting host and
# on every node (pip install snakemake==9.27.1 snakemake-storage-plugin-s3,
# and the executor's plugin), the blindspots binary, the study's config and
# the files it names at the same absolute paths on every node, and
# credentials for the bucket (AWS_ACCESS_KEY_ID and AWS_SECRET_ACCESS_KEY,
# or the settings below). Each job downloads the tables it reads and their
# records into a folder of its own, runs its partition with --isolated, and
# uploads its tables and record. The test suite runs this set-up against a
# local S3 server (moto) through the cluster-generic executor.
default-storage-provider: s3
default-storage-prefix: "s3://your-bucket/blindspots"  # set yours
shared-fs-usage: none
# Each job fetches the Snakefile from the bucket (the Kubernetes executor does so by itself).
job-deploy-sources: true
# storage-s3-endpoint-url: "https://s3.example.org"  # for a store other than AWS
# storage-s3-access-key: "..."
# storage-s3-secret-key: "..."
jobs: 50
latency-wait: 60
