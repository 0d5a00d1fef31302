# fertility-usd command line in a container.
#   docker build -t fertility-usd .
#   docker run --rm -v "$PWD:/data" fertility-usd <command> ...   (files in the current folder)
#   docker run --rm --cpus 4 -e JOB_COMPLETION_INDEX=2 -v /shots:/data fertility-usd groom shot.usda \
#       -o cache.usda --frames 1001-1100 --per-frame-layers cache --chunk 10      (one chunk: docs/farm.md)

# The wheel is built where a C compiler is (the compiled kernels of fertility_usd.core.native;
# without one the install would still work, on the slower numpy path); the image that runs
# it carries no compiler.
FROM python:3.11-slim AS build
RUN apt-get update && apt-get install -y --no-install-recommends gcc libc6-dev \
    && rm -rf /var/lib/apt/lists/*
COPY . /src
RUN pip wheel --no-cache-dir --no-deps --wheel-dir /wheels /src

FROM python:3.11-slim

ENV PYTHONDONTWRITEBYTECODE=1 \
    PYTHONUNBUFFERED=1 \
    PIP_NO_INPUT=1 \
    PIP_DISABLE_PIP_VERSION_CHECK=1

COPY --from=build /wheels /wheels
RUN pip install --no-cache-dir /wheels/*.whl \
    && rm -rf /wheels \
    && python -c "from fertility_usd.core import native; assert native.library() is not None, native.status()" \
    && useradd --create-home --uid 1000 fur \
    && mkdir -p /data \
    && chown fur:fur /data

COPY docker/entrypoint.sh /usr/local/bin/fertility-usd-entrypoint
USER fur
WORKDIR /data
# sizes PXR_WORK_THREAD_LIMIT / FERTILITY_THREADS to the CPUs given (docs/farm.md), then runs fertility-usd
ENTRYPOINT ["fertility-usd-entrypoint"]
CMD ["--help"]
