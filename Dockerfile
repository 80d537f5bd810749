# shutterscope in a container, for the Kubernetes recipe (docs/SCALING.md)
# or any scheduler that runs images:
#   docker build -t shutterscope:latest .
#   docker run --rm -v $PWD:/data shutterscope:latest batch /data/clips.csv -o /data/records.jsonl --weights /data/raft-small.h5
# scripts/setup.sh installs the project's Debian packages and builds into
# /src/build, as on a fresh Debian 12 machine (README, "Set up, run, test").
# Converted RAFT weights are not in the repository: mount them and pass --weights.
FROM debian:12
ENV DEBIAN_FRONTEND=noninteractive
WORKDIR /src
COPY . /src
# setup.sh is idempotent and apt-gets what is missing; the apt lists are
# dropped afterwards to keep the layer smaller.
RUN bash scripts/setup.sh && rm -rf /var/lib/apt/lists/* \
    && ln -s /src/build/shutterscope /usr/local/bin/shutterscope \
    && shutterscope --version
ENTRYPOINT ["shutterscope"]
CMD ["--help"]
