# Snakemake profile for a SLURM cluster with a shared filesystem:
#
#   blindspots snakefile --out Snakefile
#   snakemake -s Snakefile --profile profiles/slurm
#
# Needs snakemake and snakemake-executor-plugin-slurm on the submitting
# host (pip install snakemake snakemake-executor-plugin-slurm), and the
# blindspots binary the Snakefile names reachable from every node. One SLURM
# job per partition or shard (no array jobs); each rule asks for its threads
# (`threads` below for the stages that spread a partition over threads,
# else 1) and mem_mb from the stage's own estimate.
executor: slurm
config:
  - threads=8
jobs: 100
latency-wait: 60
default-resources:
  # Set these for your site.
  slurm_partition: "main"
  runtime: 120
