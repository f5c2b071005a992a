# ptzlab in a container: the course's locked environment (environment.txt) with the CPU build of torch,
# the clone installed in place (/opt/ptzlab), JupyterLab on port 8888, run as an unprivileged user
# (jovyan, uid 1000, as JupyterHub's Docker and Kubernetes spawners expect).
#   docker build -t ptzlab .
#   docker run --rm -p 8888:8888 ptzlab          (then open the http://127.0.0.1:8888/lab?token=... line)
# docs/teaching.md ("On a course server") builds a JupyterHub image from it.
FROM python:3.11-slim-bookworm

# bubblewrap: the exercise grader's sandbox; git: nbgitpuller and pip's git URLs
RUN apt-get update \
 && DEBIAN_FRONTEND=noninteractive apt-get install -y --no-install-recommends bubblewrap git \
 && rm -rf /var/lib/apt/lists/*

ARG NB_USER=jovyan
ARG NB_UID=1000
ENV USER=${NB_USER} \
    HOME=/home/${NB_USER} \
    PIP_NO_CACHE_DIR=1 \
    PIP_DISABLE_PIP_VERSION_CHECK=1 \
    MPLBACKEND=Agg
RUN useradd --create-home --uid ${NB_UID} --shell /bin/bash ${NB_USER}

# the clone lives outside the home folder, which JupyterHub mounts a persistent volume over
WORKDIR /opt/ptzlab
COPY --chown=${NB_UID}:${NB_UID} . .
# the lock, with torch 2.13.0 from the CPU index (2.13.0+cpu: no CUDA libraries)
RUN pip install -r environment.txt --extra-index-url https://download.pytorch.org/whl/cpu \
 && python -c "import torch, ptzlab; assert not torch.version.cuda, torch.__version__"

USER ${NB_USER}
EXPOSE 8888
CMD ["python", "-m", "ptzlab", "lab", "--ip", "0.0.0.0", "--port", "8888", "--no-browser"]
