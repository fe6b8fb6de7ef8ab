# One image for every service of compose.yaml; the command picks the service.
FROM python:3.11-slim
WORKDIR /app
COPY . /app
RUN pip install --no-cache-dir . \
 && cd / && python -c "from services.matcher.search import warm_compiled; warm_compiled()"  # the installed copy
