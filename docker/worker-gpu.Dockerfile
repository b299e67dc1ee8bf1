# fragtrack worker with CUDA torch: Mask R-CNN segmentation (training and inference) on a GPU.
# The CUDA 13.0 runtime comes with the torch wheels (nvidia-* packages); the host needs an
# NVIDIA driver for CUDA 13 and the NVIDIA container toolkit (docker run --gpus all).
# Build from the repository root:
#   docker build -f docker/worker-gpu.Dockerfile -t fragtrack/worker-gpu:0.2.0 .
# Base pinned to an exact release (pin its digest too where your registry policy wants it).
FROM python:3.11.7-slim-bookworm

ENV NVIDIA_VISIBLE_DEVICES=all \
    NVIDIA_DRIVER_CAPABILITIES=compute,utility \
    PIP_NO_CACHE_DIR=1 \
    PIP_DISABLE_PIP_VERSION_CHECK=1 \
    PYTHONDONTWRITEBYTECODE=1 \
    PYTHONUNBUFFERED=1 \
    VIRTUAL_ENV=/opt/venv \
    PATH=/opt/venv/bin:$PATH

# Shared libraries that the OpenCV, pycolmap and torch wheels expect; ffmpeg comes with
# imageio-ffmpeg.
RUN apt-get update \
    && apt-get install --yes --no-install-recommends libglib2.0-0 libgomp1 \
    && rm -rf /var/lib/apt/lists/*

RUN python -m venv /opt/venv
WORKDIR /opt/fragtrack

# Dependencies first (a layer that changes only with pyproject.toml): exactly
# [project].dependencies, generated from pyproject.toml, no second list.
COPY pyproject.toml docker/requirements.py /opt/fragtrack/
RUN python requirements.py pyproject.toml > /tmp/requirements.txt \
    && python requirements.py pyproject.toml --only torch,torchvision > /tmp/torch.txt \
    && pip install --index-url https://download.pytorch.org/whl/cu130 --requirement /tmp/torch.txt \
    && pip install --requirement /tmp/requirements.txt \
    && pip check

# The project itself, without touching the dependencies installed above.
COPY README.md deploy.yaml /opt/fragtrack/
COPY fragtrack /opt/fragtrack/fragtrack
COPY tasks /opt/fragtrack/tasks
COPY flows /opt/fragtrack/flows
RUN pip install --no-deps /opt/fragtrack && pip check

RUN useradd --uid 10001 --create-home --shell /usr/sbin/nologin fragtrack
USER 10001:10001
ENV HOME=/home/fragtrack \
    PREFECT_HOME=/home/fragtrack/.prefect \
    DO_NOT_TRACK=1 \
    PREFECT_SERVER_ANALYTICS_ENABLED=false \
    OPENBLAS_NUM_THREADS=1

# As a flow-run image (docker/kubernetes pools) Prefect supplies the command; run on its own,
# the image is a process worker.
CMD ["prefect", "worker", "start", "--pool", "fragtrack-kubernetes"]
