# The cadloc service. Build from the repository root: docker build -f docker/Dockerfile -t cadloc .
FROM python:3.11-slim
RUN apt-get update && apt-get install -y --no-install-recommends libgl1 libglu1-mesa libxrender1 libusb-1.0-0 \
    && rm -rf /var/lib/apt/lists/*
WORKDIR /app
COPY pyproject.toml README.md ./
COPY cad cad
COPY alignment alignment
COPY robot robot
COPY service service
RUN pip install --no-cache-dir . "dask[distributed]"
ENV CADLOC_DATA_DIR=/data
VOLUME /data
EXPOSE 8000
# binding beyond loopback needs API keys: provision hashes with CADLOC_API_KEYS=write:<sha256 hex>
CMD ["cadloc", "serve", "--host", "0.0.0.0", "--port", "8000"]
