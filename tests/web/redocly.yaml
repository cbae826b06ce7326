# @redocly/cli lint of the served OpenAPI document (tests/web/lint_openapi.mjs).
extends:
  - recommended
rules:
  # The API has no licence or public server list to declare: it runs where it is started.
  info-license: off
  no-server-example.com: off
  no-empty-servers: off
