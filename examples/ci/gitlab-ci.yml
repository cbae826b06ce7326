# GitLab CI: gate a change on the paper experiment's figures. Copy into .gitlab-ci.yml (or
# `include:` it). The job builds jointlab, starts its server, submits examples/ci/gate.json with
# its thresholds, and fails the pipeline when one is missed (exit 1) or the job fails (exit 3).
# GitLab shows each threshold as a test case (the JUnit report); the plots are artifacts.
stages: [test]

jointlab-gate:
  stage: test
  image: debian:12
  variables:
    DEBIAN_FRONTEND: noninteractive
  before_script:
    - apt-get update -qq && apt-get install -y -qq --no-install-recommends sudo ca-certificates curl
    - ./scripts/setup.sh
    - ./scripts/build.sh
  script:
    - JOINTLAB=build/jointlab examples/ci/gate.sh examples/ci/gate.json ci-out
  artifacts:
    when: always
    expire_in: 30 days
    expose_as: jointlab plots
    paths:
      - ci-out/
    reports:
      junit: ci-out/junit.xml
