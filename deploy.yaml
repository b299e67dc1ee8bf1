# Prefect 3 deployments of fragtrack (the prefect.yaml format, under another name).
#
#   prefect work-pool create fragtrack-process --type process
#   prefect work-pool create fragtrack-docker --type docker          # needs prefect-docker
#   prefect work-pool create fragtrack-kubernetes --type kubernetes  # needs prefect-kubernetes
#   FRAGTRACK_ARCHIVE=/data/archive FRAGTRACK_STORE=s3://results/fragtrack \
#   FRAGTRACK_PROJECT_DIR=$PWD FRAGTRACK_S3_ENDPOINT=http://minio:9000 \
#     prefect --no-prompt deploy --all --prefect-file deploy.yaml
#   OPENBLAS_NUM_THREADS=1 prefect worker start --pool fragtrack-process
#
# The four FRAGTRACK_* variables are read at deploy time (set all four; the endpoint may be
# an empty string for AWS itself) and become parameters, pull steps and job variables.
#
# Which pool runs what (docker/README.md): fragtrack-process runs the flows in this checkout
# on one machine; fragtrack-docker runs them in the CPU worker image; fragtrack-kubernetes in
# the GPU image (Mask R-CNN segmentation). The store URL must be reachable from every worker:
# a shared folder or S3 (endpoint in FRAGTRACK_S3_ENDPOINT); the archive is a mounted folder.
# OPENBLAS_NUM_THREADS=1: tasks run in threads and chunk processes, one core each; BLAS threads
# on top of them made runs up to 4x slower at random (benchmarks/RESULTS.md, orchestration).
# The process pool inherits the worker's environment: start that worker with it set too.
# Several workers on one machine: pin each to its cores (`taskset -c 0 prefect worker start
# ...`; a run segments in a process per core it may use) or give the runs
# `orchestration: {segment_processes: 1}`; each unpinned run otherwise starts a process per
# core of the machine (benchmarks/RESULTS.md, two workers).
# Mask R-CNN segmentation needs its weights file in the run's config (docs/maskrcnn.md).
name: fragtrack
prefect-version: ">=3.1,<4"

build: null
push: null

# The process pool runs the flows from the checkout that deployed them.
pull:
  - prefect.deployments.steps.set_working_directory:
      directory: "{{ $FRAGTRACK_PROJECT_DIR }}"

definitions:
  schedules:
    nightly: &nightly
      cron: "0 2 * * *"
      timezone: "UTC"
      active: true
  parameters:
    archive: &archive_parameters
      archive_url: "{{ $FRAGTRACK_ARCHIVE }}"
      store_url: "{{ $FRAGTRACK_STORE }}"
      max_concurrent: 4
    rerun: &rerun_parameters
      store_url: "{{ $FRAGTRACK_STORE }}"
      failed_only: true
  images:
    cpu: &cpu_image "fragtrack/worker-cpu:0.2.0"
    gpu: &gpu_image "fragtrack/worker-gpu:0.2.0"
  # Code inside the images lives in /opt/fragtrack (docker/*.Dockerfile).
  image_pull: &image_pull
    - prefect.deployments.steps.set_working_directory:
        directory: /opt/fragtrack

deployments:
  - name: archive-nightly
    description: Every experiment of the archive, nightly; finished ones come from the cache.
    entrypoint: flows/archive.py:archive_flow
    tags: [fragtrack, archive]
    parameters: *archive_parameters
    schedules:
      - *nightly
    work_pool:
      name: fragtrack-process
      work_queue_name: default

  - name: rerun-failed
    description: Rerun the experiments of the store whose manifests record a failure.
    entrypoint: flows/rerun.py:rerun_flow
    tags: [fragtrack, rerun]
    parameters: *rerun_parameters
    work_pool:
      name: fragtrack-process
      work_queue_name: default

  - name: archive-docker
    description: The archive flow in the CPU worker image (schedule off; turn on instead of the process one).
    entrypoint: flows/archive.py:archive_flow
    tags: [fragtrack, archive, docker]
    parameters: *archive_parameters
    schedules:
      - cron: "0 2 * * *"
        timezone: "UTC"
        active: false
    pull: *image_pull
    work_pool:
      name: fragtrack-docker
      job_variables:
        image: *cpu_image
        image_pull_policy: IfNotPresent
        env:
          FRAGTRACK_S3_ENDPOINT: "{{ $FRAGTRACK_S3_ENDPOINT }}"
          OPENBLAS_NUM_THREADS: "1"

  - name: archive-kubernetes-gpu
    description: The archive flow on Kubernetes in the GPU image (Mask R-CNN segmentation).
    entrypoint: flows/archive.py:archive_flow
    tags: [fragtrack, archive, kubernetes, gpu]
    parameters: *archive_parameters
    pull: *image_pull
    work_pool:
      name: fragtrack-kubernetes
      job_variables:
        image: *gpu_image
        image_pull_policy: IfNotPresent
        env:
          FRAGTRACK_S3_ENDPOINT: "{{ $FRAGTRACK_S3_ENDPOINT }}"
          OPENBLAS_NUM_THREADS: "1"
