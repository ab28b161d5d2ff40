# attune's container image: the release binary, the web pages, the shaders and the studies on a
# slim Debian with Mesa's software rasteriser, run as a non-root user. Nothing of the build is in
# it: `scripts/package` builds the binary on the host (same Debian release, same glibc) and this
# file only copies it. Build: `scripts/package image` (or `podman build -f Containerfile .` after
# `scripts/package deb`, which leaves the stripped binary in target/package/).
ARG BASE=docker.io/library/debian:bookworm-slim
FROM ${BASE}

ARG VERSION=0.1.0
# Where the source is and which commit: scripts/package fills them from git.
ARG SOURCE=unknown
ARG REVISION=unknown
LABEL org.opencontainers.image.title="attune" \
      org.opencontainers.image.description="Web labeling server for learning contextually-adaptive rewards via calibrated features" \
      org.opencontainers.image.version="${VERSION}" \
      org.opencontainers.image.source="${SOURCE}" \
      org.opencontainers.image.revision="${REVISION}" \
      org.opencontainers.image.licenses="MIT OR Apache-2.0"

# Mesa: lavapipe (Vulkan) and llvmpipe (EGL/GL) draw the point clouds on the CPU. curl: the
# health check. Nothing else.
RUN apt-get update \
 && apt-get install -y --no-install-recommends mesa-vulkan-drivers libegl1 libegl-mesa0 libgl1-mesa-dri curl ca-certificates \
 && rm -rf /var/lib/apt/lists/* \
 && useradd --system --uid 10001 --home-dir /var/lib/attune --shell /usr/sbin/nologin attune \
 && mkdir -p /var/lib/attune /etc/attune \
 && chown attune:attune /var/lib/attune

COPY target/package/attune /usr/bin/attune
COPY web /usr/share/attune/web
COPY shaders /usr/share/attune/shaders
COPY studies /etc/attune/studies

# Every `serve` setting has an ATTUNE_* variable (`attune serve --help`); these are the image's.
ENV ATTUNE_ADDR=0.0.0.0:8080 \
    DATABASE_URL=sqlite:///var/lib/attune/attune.db \
    ATTUNE_STUDIES=/etc/attune/studies \
    ATTUNE_WEB_DIR=/usr/share/attune/web \
    XDG_RUNTIME_DIR=/tmp

USER attune
WORKDIR /var/lib/attune
# The SQLite file (and anything else attune writes) and the studies live on volumes: a new
# container on the same volumes is the same study.
VOLUME ["/var/lib/attune", "/etc/attune/studies"]
EXPOSE 8080
# The port is ATTUNE_ADDR's, whatever a lab sets it to.
HEALTHCHECK --interval=10s --timeout=3s --start-period=10s --retries=3 \
  CMD curl -fsS -o /dev/null "http://127.0.0.1:${ATTUNE_ADDR##*:}/api/health"
# SIGTERM: attune stops taking requests, finishes the ones in flight, gives back the training
# job it cannot finish and exits (docs/deploy.md); give it the 10 s `docker stop` gives.
STOPSIGNAL SIGTERM
ENTRYPOINT ["/usr/bin/attune"]
CMD ["serve"]
