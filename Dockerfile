# fertility-usd command line in a container.
#   docker build -t fertility-usd .
#   docker run --rm -v "$PWD:/data" fertility-usd <command> ...   (files in the current folder)
FROM python:3.11-slim

ENV PYTHONDONTWRITEBYTECODE=1 \
    PYTHONUNBUFFERED=1 \
    PIP_NO_INPUT=1 \
    PIP_DISABLE_PIP_VERSION_CHECK=1

COPY . /src
RUN pip install --no-cache-dir /src \
    && rm -rf /src \
    && useradd --create-home --uid 1000 fur \
    && mkdir -p /data \
    && chown fur:fur /data

USER fur
WORKDIR /data
ENTRYPOINT ["fertility-usd"]
CMD ["--help"]
