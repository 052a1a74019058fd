openapi: 3.0.3
info:
  title: GAGE training service
  version: "1"
  description: |
    Submit reinforcement-learning jobs (PPO or SAC, with GAGE or the maximum-entropy
    baselines) on rapier3d tasks, watch them train, read their metrics, and download the
    trained policy as a sandboxed WebAssembly module. Sweeps run a grid of specs x seeds
    as one resource and summarize it per configuration. Evaluations run a job's or an
    uploaded policy module on fresh episodes, and may record them for a replay.
    Errors are application/problem+json (RFC 9457) with a stable `type`.
    With API keys configured, send `Authorization: Bearer <key>` (401 without a valid one);
    another tenant's job or sweep is a 404. Without keys the server runs one open tenant.
    Request bodies are read as sent: one with a Content-Encoding other than identity is a
    415. A request whose headers and body take longer than request_timeout_seconds
    (GET /v1/limits) is cut off. A tenant's quotas (GET /v1/usage) refuse work past them
    with /problems/quota-exceeded.
servers:
  - url: http://127.0.0.1:8080
# Once the server has API keys every request needs one; without keys (one open tenant,
# loopback only) none is needed: hence the empty alternative.
security:
  - bearer: []
  - {}
paths:
  /v1/jobs:
    post:
      operationId: createJob
      summary: Submit a job
      parameters:
        - name: Idempotency-Key
          in: header
          required: false
          schema: { type: string, maxLength: 255 }
      requestBody:
        required: true
        content:
          application/json:
            schema: { $ref: "#/components/schemas/JobSpec" }
      responses:
        "403": { $ref: "#/components/responses/Problem" }
        "401": { $ref: "#/components/responses/Problem" }
        "201":
          description: Created
          headers:
            Location: { schema: { type: string } }
          content:
            application/json:
              schema: { $ref: "#/components/schemas/Job" }
          links:
            GetJob: { operationId: getJob, parameters: { id: "$response.body#/id" } }
            CancelJob: { operationId: cancelJob, parameters: { id: "$response.body#/id" } }
            GetJobMetrics: { operationId: getJobMetrics, parameters: { id: "$response.body#/id" } }
            GetJobEvents: { operationId: getJobEvents, parameters: { id: "$response.body#/id" } }
            GetJobPolicyWasm: { operationId: getJobPolicyWasm, parameters: { id: "$response.body#/id" } }
            GetJobPolicy: { operationId: getJobPolicy, parameters: { id: "$response.body#/id" } }
            ActWithJobPolicy: { operationId: actWithJobPolicy, parameters: { id: "$response.body#/id" } }
            GetJobCurves: { operationId: getJobCurves, parameters: { id: "$response.body#/id" } }
        "409": { $ref: "#/components/responses/Problem" }
        "413": { $ref: "#/components/responses/Problem" }
        "422":
          description: "The spec is invalid, or its estimated memory or work exceeds this server's limits (GET /v1/limits); `errors` names each field"
          content:
            application/problem+json:
              schema: { $ref: "#/components/schemas/Problem" }
        "429":
          description: The tenant has as many queued and running jobs as the server allows
          headers:
            Retry-After: { schema: { type: integer }, description: Seconds to wait }
          content:
            application/problem+json:
              schema: { $ref: "#/components/schemas/Problem" }
    get:
      operationId: listJobs
      summary: List jobs, newest first
      parameters:
        - { name: after, in: query, required: false, description: "The previous page's next_cursor", schema: { type: string, pattern: "^c[0-9a-f]{1,15}$" } }
        - { name: limit, in: query, required: false, schema: { type: integer, minimum: 1, maximum: 100, default: 20 } }
        - { name: status, in: query, required: false, schema: { $ref: "#/components/schemas/Status" } }
        - { name: task, in: query, required: false, schema: { type: string } }
      responses:
        "401": { $ref: "#/components/responses/Problem" }
        "429": { $ref: "#/components/responses/Problem" }
        "200":
          description: A page of jobs
          content:
            application/json:
              schema: { $ref: "#/components/schemas/JobPage" }
        "422": { $ref: "#/components/responses/Problem" }
  /v1/jobs/defaults:
    get:
      operationId: getJobDefaults
      summary: The spec a new job starts from
      description: >-
        The job spec for a task (or a template over a model) and an algorithm, every field
        at its default; the sections it never reads (the other algorithm's, the other
        template's) are left out. total_steps has no
        default: the template carries a placeholder of 1000000 to edit. Submitting it
        unchanged is a valid job (within the server's limits).
      security: []
      parameters:
        - { name: task, in: query, required: true, schema: { type: string, enum: [cartpole, cartpole_swingup, pendulum, mountain_car, decoy, ant_beam, ant_ball_pole, biped_tightrope, ant_dribble, cheetah_flip, forward, velocity_tracking] }, description: "A catalog task, or with model a template (forward, velocity_tracking)" }
        - { name: algorithm, in: query, required: false, schema: { type: string, enum: [ppo, sac], default: ppo } }
        - { name: model, in: query, required: false, schema: { type: string, pattern: "^[0-9a-f]{64}$" }, description: "A model's id, for a template over it (the model is not read)" }
      responses:
        "200":
          description: The spec
          content:
            application/json:
              schema: { $ref: "#/components/schemas/JobSpec" }
        "422": { $ref: "#/components/responses/Problem" }
  /v1/jobs/{id}:
    get:
      operationId: getJob
      parameters: [{ $ref: "#/components/parameters/JobId" }]
      responses:
        "401": { $ref: "#/components/responses/Problem" }
        "429": { $ref: "#/components/responses/Problem" }
        "200":
          description: The job
          content:
            application/json:
              schema: { $ref: "#/components/schemas/Job" }
        "404": { $ref: "#/components/responses/Problem" }
  /v1/jobs/{id}/cancel:
    post:
      operationId: cancelJob
      parameters: [{ $ref: "#/components/parameters/JobId" }]
      responses:
        "401": { $ref: "#/components/responses/Problem" }
        "429": { $ref: "#/components/responses/Problem" }
        "202":
          description: Cancellation accepted
          content:
            application/json:
              schema: { $ref: "#/components/schemas/Job" }
        "404": { $ref: "#/components/responses/Problem" }
        "409": { $ref: "#/components/responses/Problem" }
  /v1/jobs/{id}/metrics:
    get:
      operationId: getJobMetrics
      parameters:
        - { $ref: "#/components/parameters/JobId" }
        - { name: after_step, in: query, required: false, description: "Rows after this env step", schema: { type: integer, format: int64, minimum: -1 } }
        - { name: limit, in: query, required: false, schema: { type: integer, minimum: 1, maximum: 10000, default: 1000 } }
        - { name: format, in: query, required: false, schema: { type: string, enum: [json, csv] } }
      responses:
        "401": { $ref: "#/components/responses/Problem" }
        "429": { $ref: "#/components/responses/Problem" }
        "200":
          description: One row per iteration (PPO) or per log_every steps (SAC)
          content:
            application/json:
              schema:
                type: object
                required: [metrics]
                properties:
                  metrics: { type: array, items: { type: object, additionalProperties: { type: number, nullable: true } } }
            text/csv:
              schema: { type: string }
        "404": { $ref: "#/components/responses/Problem" }
        "422": { $ref: "#/components/responses/Problem" }
  /v1/jobs/{id}/events:
    get:
      operationId: getJobEvents
      parameters:
        - { $ref: "#/components/parameters/JobId" }
        - { name: after, in: query, required: false, description: "Events after this event number", schema: { type: integer, format: int64, minimum: 0 } }
        - { name: limit, in: query, required: false, schema: { type: integer, minimum: 1, maximum: 1000, default: 100 } }
      responses:
        "401": { $ref: "#/components/responses/Problem" }
        "429": { $ref: "#/components/responses/Problem" }
        "200":
          description: State changes, retries and errors
          content:
            application/json:
              schema:
                type: object
                required: [events]
                properties:
                  events: { type: array, items: { $ref: "#/components/schemas/Event" } }
        "404": { $ref: "#/components/responses/Problem" }
        "422": { $ref: "#/components/responses/Problem" }
  /v1/jobs/{id}/events/stream:
    get:
      operationId: streamJobEvents
      description: Server-sent events; each state change has its event number as id (resume with Last-Event-ID); `progress` events; a final `done`, or, once the stream's API key is revoked or expires, a final `unauthorized` (checked again every second).
      parameters:
        - { $ref: "#/components/parameters/JobId" }
        - { name: Last-Event-ID, in: header, required: false, schema: { type: string } }
      responses:
        "401": { $ref: "#/components/responses/Problem" }
        "429": { $ref: "#/components/responses/Problem" }
        "200":
          description: An event stream
          content:
            text/event-stream:
              schema: { type: string }
        "404": { $ref: "#/components/responses/Problem" }
  /v1/jobs/{id}/policy.wasm:
    get:
      operationId: getJobPolicyWasm
      description: |
        The trained policy as a self-contained WebAssembly module (ABI version 1: no
        imports; observation normalization, the network and GAGE sampling inside). The
        final policy is stored when the job succeeds; `source=checkpoint` compiles the
        latest checkpoint now, for a running job. The ETag is the module's sha256.
      parameters:
        - { $ref: "#/components/parameters/JobId" }
        - { $ref: "#/components/parameters/PolicySource" }
        - { name: If-None-Match, in: header, required: false, schema: { type: string } }
      responses:
        "401": { $ref: "#/components/responses/Problem" }
        "429": { $ref: "#/components/responses/Problem" }
        "200":
          description: The module
          headers:
            ETag: { schema: { type: string }, description: The quoted sha256 of the module }
            Content-Disposition: { schema: { type: string } }
          content:
            application/wasm:
              schema: { type: string, format: binary }
        "304": { description: The module is the one the client has }
        "404": { $ref: "#/components/responses/Problem" }
        "409": { $ref: "#/components/responses/Problem" }
        "422": { $ref: "#/components/responses/Problem" }
  /v1/jobs/{id}/policy:
    get:
      operationId: getJobPolicy
      description: What the policy module's `gage.policy` section says, with its sha256 and size.
      parameters:
        - { $ref: "#/components/parameters/JobId" }
        - { $ref: "#/components/parameters/PolicySource" }
      responses:
        "401": { $ref: "#/components/responses/Problem" }
        "429": { $ref: "#/components/responses/Problem" }
        "200":
          description: The policy's metadata
          content:
            application/json:
              schema: { $ref: "#/components/schemas/PolicyInfo" }
        "404": { $ref: "#/components/responses/Problem" }
        "409": { $ref: "#/components/responses/Problem" }
        "422": { $ref: "#/components/responses/Problem" }
  /v1/jobs/{id}/act:
    post:
      operationId: actWithJobPolicy
      description: |
        Actions for a batch of raw observations, computed by the job's final policy module
        in the server's wasmtime sandbox (fuel and memory limits), in the task's units.
      parameters:
        - { $ref: "#/components/parameters/JobId" }
      requestBody:
        required: true
        content:
          application/json:
            schema: { $ref: "#/components/schemas/ActRequest" }
      responses:
        "401": { $ref: "#/components/responses/Problem" }
        "429": { $ref: "#/components/responses/Problem" }
        "200":
          description: One action row per observation row
          content:
            application/json:
              schema: { $ref: "#/components/schemas/ActResponse" }
        "404": { $ref: "#/components/responses/Problem" }
        "409": { $ref: "#/components/responses/Problem" }
        "422": { $ref: "#/components/responses/Problem" }
  /v1/jobs/{id}/curves.svg:
    get:
      operationId: getJobCurves
      description: "The job's learning curves against env steps: episode return, goal achievement, g, and (for Gaussian policies) mean sigma with its floor sigma_LB."
      parameters: [{ $ref: "#/components/parameters/JobId" }]
      responses:
        "401": { $ref: "#/components/responses/Problem" }
        "429": { $ref: "#/components/responses/Problem" }
        "200":
          description: An SVG document
          content:
            image/svg+xml:
              schema: { type: string }
        "404": { $ref: "#/components/responses/Problem" }
  /v1/sweeps:
    post:
      operationId: createSweep
      summary: Submit a sweep (a base spec, a grid of values, seeds) as one resource
      description: |
        Every child spec is expanded and validated, and held to this server's limits,
        before anything is stored; the sweep and all its children are created in one
        transaction. At most 500 children (configurations x seeds) and 100 seeds. The
        children count towards the tenant's queued-jobs quota (GET /v1/usage).
      parameters:
        - name: Idempotency-Key
          in: header
          required: false
          schema: { type: string, maxLength: 255 }
      requestBody:
        required: true
        content:
          application/json:
            schema: { $ref: "#/components/schemas/SweepSpec" }
      responses:
        "403": { $ref: "#/components/responses/Problem" }
        "401": { $ref: "#/components/responses/Problem" }
        "201":
          description: Created
          headers:
            Location: { schema: { type: string } }
          content:
            application/json:
              schema: { $ref: "#/components/schemas/Sweep" }
          links:
            GetSweep: { operationId: getSweep, parameters: { id: "$response.body#/id" } }
            CancelSweep: { operationId: cancelSweep, parameters: { id: "$response.body#/id" } }
            GetSweepSummaryCsv: { operationId: getSweepSummaryCsv, parameters: { id: "$response.body#/id" } }
            GetSweepCurves: { operationId: getSweepCurves, parameters: { id: "$response.body#/id" } }
        "409": { $ref: "#/components/responses/Problem" }
        "413": { $ref: "#/components/responses/Problem" }
        "422":
          description: "The sweep is invalid: `errors` names the field (`grid.<path>` for a grid entry, with the configuration and the child field in the message; `base.<field>` for the base)"
          content:
            application/problem+json:
              schema: { $ref: "#/components/schemas/Problem" }
        "429":
          description: The children would take the tenant over its cap on queued and running jobs
          headers:
            Retry-After: { schema: { type: integer }, description: Seconds to wait }
          content:
            application/problem+json:
              schema: { $ref: "#/components/schemas/Problem" }
    get:
      operationId: listSweeps
      summary: List sweeps, newest first
      parameters:
        - { name: after, in: query, required: false, description: "The previous page's next_cursor", schema: { type: string, pattern: "^c[0-9a-f]{1,15}$" } }
        - { name: limit, in: query, required: false, schema: { type: integer, minimum: 1, maximum: 100, default: 20 } }
      responses:
        "401": { $ref: "#/components/responses/Problem" }
        "429": { $ref: "#/components/responses/Problem" }
        "200":
          description: A page of sweeps
          content:
            application/json:
              schema: { $ref: "#/components/schemas/SweepPage" }
        "422": { $ref: "#/components/responses/Problem" }
  /v1/sweeps/{id}:
    get:
      operationId: getSweep
      description: The sweep's children per configuration and its summary over the children that succeeded.
      parameters: [{ $ref: "#/components/parameters/SweepId" }]
      responses:
        "401": { $ref: "#/components/responses/Problem" }
        "429": { $ref: "#/components/responses/Problem" }
        "200":
          description: The sweep
          content:
            application/json:
              schema: { $ref: "#/components/schemas/Sweep" }
        "404": { $ref: "#/components/responses/Problem" }
  /v1/sweeps/{id}/cancel:
    post:
      operationId: cancelSweep
      description: Cancels every child not yet ended (queued ones at once, running ones at their next iteration).
      parameters: [{ $ref: "#/components/parameters/SweepId" }]
      responses:
        "401": { $ref: "#/components/responses/Problem" }
        "429": { $ref: "#/components/responses/Problem" }
        "202":
          description: Cancellation accepted
          content:
            application/json:
              schema: { $ref: "#/components/schemas/Sweep" }
        "404": { $ref: "#/components/responses/Problem" }
        "409": { $ref: "#/components/responses/Problem" }
  /v1/sweeps/{id}/summary.csv:
    get:
      operationId: getSweepSummaryCsv
      description: "The summary as CSV, one row per configuration and metric: configuration,values,metric,seeds,mean,sd,ci_low,ci_high,success_fraction,policy_success_fraction,u_vs_c0,p_vs_c0 (empty cells where a value is absent). `gage sweep` writes the same file."
      parameters: [{ $ref: "#/components/parameters/SweepId" }]
      responses:
        "401": { $ref: "#/components/responses/Problem" }
        "429": { $ref: "#/components/responses/Problem" }
        "200":
          description: The summary
          content:
            text/csv:
              schema: { type: string }
        "404": { $ref: "#/components/responses/Problem" }
  /v1/sweeps/{id}/curves.svg:
    get:
      operationId: getSweepCurves
      description: One metric against env steps, per configuration the mean over its children with a one-sd band.
      parameters:
        - { $ref: "#/components/parameters/SweepId" }
        - { name: metric, in: query, required: false, description: "A logged column (goal_achievement, episode_return, g, sigma_mean, ...)", schema: { type: string, default: goal_achievement } }
      responses:
        "401": { $ref: "#/components/responses/Problem" }
        "429": { $ref: "#/components/responses/Problem" }
        "200":
          description: An SVG document
          content:
            image/svg+xml:
              schema: { type: string }
        "404": { $ref: "#/components/responses/Problem" }
        "422": { $ref: "#/components/responses/Problem" }
  /v1/limits:
    get:
      operationId: getLimits
      summary: What this server admits of one request
      responses:
        "401": { $ref: "#/components/responses/Problem" }
        "429": { $ref: "#/components/responses/Problem" }
        "200":
          description: The limits
          content:
            application/json:
              schema: { $ref: "#/components/schemas/Limits" }
  /v1/usage:
    get:
      operationId: getUsage
      summary: The tenant's quotas in force and what it uses of each
      description: |
        Quotas are set per deployment and per tenant with `gage tenants set`; a tenant's
        own override the deployment's, which override the built-in defaults.
      responses:
        "401": { $ref: "#/components/responses/Problem" }
        "429": { $ref: "#/components/responses/Problem" }
        "200":
          description: Quotas and usage
          content:
            application/json:
              schema: { $ref: "#/components/schemas/Usage" }
  /v1/tasks:
    get:
      operationId: listTasks
      security: []
      responses:
        "200":
          description: The task catalog
          content:
            application/json:
              schema:
                type: object
                required: [tasks]
                properties:
                  tasks: { type: array, items: { $ref: "#/components/schemas/Task" } }
  /v1/tasks/{name}:
    get:
      operationId: getTask
      security: []
      parameters:
        - { name: name, in: path, required: true, schema: { type: string } }
      responses:
        "200":
          description: One task
          content:
            application/json:
              schema: { $ref: "#/components/schemas/Task" }
        "404": { $ref: "#/components/responses/Problem" }
  /v1/tasks/{name}/scene:
    get:
      operationId: getTaskScene
      description: The task's bodies, each with its shapes in its own frame and its pose at reset, in the order recorded poses follow.
      security: []
      parameters:
        - { name: name, in: path, required: true, schema: { type: string } }
      responses:
        "200":
          description: The scene
          content:
            application/json:
              schema: { $ref: "#/components/schemas/Scene" }
        "404": { $ref: "#/components/responses/Problem" }
  /v1/evaluations:
    post:
      operationId: createEvaluation
      description: |
        Runs a policy module on fresh episodes of a task, on a worker, in the sandbox (fuel
        per step, the server's wall-time limit): a job's policy (a JSON body naming the job)
        or an uploaded module (an application/wasm body, the other parameters in the query
        string, `task_params` there as JSON text). Each episode has its own instance of the
        module, its sampler seeded with `seed + i`. A module the sandbox refuses, or whose
        sizes or metadata do not fit the task, is a 422 naming `module` or `task`.
      parameters:
        - { name: task, in: query, required: false, schema: { type: string }, description: "Uploads: the task (default: the one the module's metadata names)" }
        - { name: episodes, in: query, required: false, schema: { type: integer, minimum: 1, default: 10 } }
        - { name: seed, in: query, required: false, schema: { type: integer, format: int64, minimum: 0, maximum: 9007199254740991, default: 0 } }
        - { name: mode, in: query, required: false, schema: { type: string, enum: [deterministic, stochastic], default: deterministic } }
        - { name: goal_achievement, in: query, required: false, schema: { type: number, minimum: 0, maximum: 1 } }
        - { name: task_params, in: query, required: false, schema: { type: string }, description: "Uploads: task parameters as JSON text, e.g. {\"weights\":{\"torque\":0}}" }
        - { name: record, in: query, required: false, schema: { type: integer, minimum: 0, default: 0 } }
      requestBody:
        required: true
        content:
          application/json:
            schema: { $ref: "#/components/schemas/EvaluationCreate" }
          application/wasm:
            schema: { type: string, format: binary }
      responses:
        "403": { $ref: "#/components/responses/Problem" }
        "401": { $ref: "#/components/responses/Problem" }
        "201":
          description: The evaluation, queued
          headers:
            Location: { schema: { type: string } }
          content:
            application/json:
              schema: { $ref: "#/components/schemas/Evaluation" }
        "404": { $ref: "#/components/responses/Problem" }
        "409": { $ref: "#/components/responses/Problem" }
        "413": { $ref: "#/components/responses/Problem" }
        "415": { $ref: "#/components/responses/Problem" }
        "422": { $ref: "#/components/responses/Problem" }
        "429": { $ref: "#/components/responses/Problem" }
    get:
      operationId: listEvaluations
      description: The tenant's evaluations, newest first.
      parameters:
        - { name: after, in: query, required: false, schema: { type: string, pattern: "^c[0-9a-f]{1,15}$" } }
        - { name: limit, in: query, required: false, schema: { type: integer, minimum: 1, maximum: 100, default: 20 } }
      responses:
        "401": { $ref: "#/components/responses/Problem" }
        "429": { $ref: "#/components/responses/Problem" }
        "200":
          description: One page
          content:
            application/json:
              schema: { $ref: "#/components/schemas/EvaluationPage" }
        "422": { $ref: "#/components/responses/Problem" }
  /v1/evaluations/{id}:
    get:
      operationId: getEvaluation
      parameters: [{ $ref: "#/components/parameters/EvaluationId" }]
      responses:
        "401": { $ref: "#/components/responses/Problem" }
        "429": { $ref: "#/components/responses/Problem" }
        "200":
          description: The evaluation, with its per-episode results once it has succeeded
          content:
            application/json:
              schema: { $ref: "#/components/schemas/Evaluation" }
        "404": { $ref: "#/components/responses/Problem" }
  /v1/evaluations/{id}/module.wasm:
    get:
      operationId: getEvaluationModule
      description: The policy module the evaluation runs (a replay runs it again in the browser).
      parameters: [{ $ref: "#/components/parameters/EvaluationId" }]
      responses:
        "401": { $ref: "#/components/responses/Problem" }
        "429": { $ref: "#/components/responses/Problem" }
        "200":
          description: The module
          content:
            application/wasm:
              schema: { type: string, format: binary }
        "404": { $ref: "#/components/responses/Problem" }
  /v1/evaluations/{id}/recording:
    get:
      operationId: getEvaluationRecording
      description: The recorded episodes, step by step, as `gage policy eval --record` writes them.
      parameters: [{ $ref: "#/components/parameters/EvaluationId" }]
      responses:
        "401": { $ref: "#/components/responses/Problem" }
        "429": { $ref: "#/components/responses/Problem" }
        "200":
          description: The recording
          content:
            application/json:
              schema: { $ref: "#/components/schemas/Recording" }
        "404": { $ref: "#/components/responses/Problem" }
        "409": { $ref: "#/components/responses/Problem" }
  /v1/models:
    post:
      operationId: createModel
      description: |
        Uploads a robot description (MJCF) with the files it names, checks it by loading
        it, and stores it for the tenant under its content id (the sha256 over the files'
        paths and contents). One multipart/form-data request: the part named `model` is
        the description, each part named `file` a file it names (included XML, STL or OBJ
        meshes); every part's filename is its path relative to the description. Uploading
        the same files again returns the stored model (200). A model that does not check
        is a 422 naming `model` or `file`, with the file, line and element where there is
        one. A multipart body whose framing cannot be read (part headers that are not
        UTF-8) is a 400.
      requestBody:
        required: true
        content:
          multipart/form-data:
            schema:
              type: object
              required: [model]
              properties:
                model: { type: string, format: binary, description: "The description (MJCF)" }
                file: { type: array, items: { type: string, format: binary }, description: "Files the description names" }
      responses:
        "401": { $ref: "#/components/responses/Problem" }
        "429": { $ref: "#/components/responses/Problem" }
        "200":
          description: The same files were stored already
          content:
            application/json:
              schema: { $ref: "#/components/schemas/Model" }
        "201":
          description: The model, stored
          headers:
            Location: { schema: { type: string } }
          content:
            application/json:
              schema: { $ref: "#/components/schemas/Model" }
        "400": { $ref: "#/components/responses/Problem" }
        "403": { $ref: "#/components/responses/Problem" }
        "413": { $ref: "#/components/responses/Problem" }
        "415": { $ref: "#/components/responses/Problem" }
        "422": { $ref: "#/components/responses/Problem" }
    get:
      operationId: listModels
      description: The tenant's models, newest first.
      parameters:
        - { name: after, in: query, required: false, schema: { type: string, pattern: "^c[0-9a-f]{1,15}$" } }
        - { name: limit, in: query, required: false, schema: { type: integer, minimum: 1, maximum: 100, default: 20 } }
      responses:
        "401": { $ref: "#/components/responses/Problem" }
        "429": { $ref: "#/components/responses/Problem" }
        "200":
          description: One page
          content:
            application/json:
              schema: { $ref: "#/components/schemas/ModelPage" }
        "422": { $ref: "#/components/responses/Problem" }
  /v1/models/{id}:
    get:
      operationId: getModel
      parameters: [{ $ref: "#/components/parameters/ModelId" }]
      responses:
        "401": { $ref: "#/components/responses/Problem" }
        "429": { $ref: "#/components/responses/Problem" }
        "200":
          description: The model, with its bodies, joints, actuators, degrees of freedom, mass and time step
          content:
            application/json:
              schema: { $ref: "#/components/schemas/Model" }
        "404": { $ref: "#/components/responses/Problem" }
    delete:
      operationId: deleteModel
      description: Deletes the model; one that a job trains on stays (409).
      parameters: [{ $ref: "#/components/parameters/ModelId" }]
      responses:
        "401": { $ref: "#/components/responses/Problem" }
        "429": { $ref: "#/components/responses/Problem" }
        "204": { description: Deleted }
        "404": { $ref: "#/components/responses/Problem" }
        "409": { $ref: "#/components/responses/Problem" }
  /v1/models/{id}/scene:
    get:
      operationId: getModelScene
      description: The model's bodies as a replay draws them, at the built pose (z is up in a model's scene).
      parameters: [{ $ref: "#/components/parameters/ModelId" }]
      responses:
        "401": { $ref: "#/components/responses/Problem" }
        "429": { $ref: "#/components/responses/Problem" }
        "200":
          description: The scene
          content:
            application/json:
              schema: { $ref: "#/components/schemas/Scene" }
        "404": { $ref: "#/components/responses/Problem" }
  /healthz:
    get:
      operationId: health
      security: []
      responses:
        "200": { description: The process is up }
  /readyz:
    get:
      operationId: ready
      security: []
      responses:
        "200": { description: The database is reachable }
        "503": { $ref: "#/components/responses/Problem" }
  /metrics:
    get:
      operationId: prometheusMetrics
      security: []
      responses:
        "200":
          description: Prometheus text exposition
          content:
            text/plain:
              schema: { type: string }
  /openapi.yaml:
    get:
      operationId: openapi
      security: []
      responses:
        "200":
          description: This document
          content:
            application/yaml:
              schema: { type: string }
components:
  securitySchemes:
    bearer: { type: http, scheme: bearer }
  parameters:
    JobId: { name: id, in: path, required: true, schema: { type: string } }
    SweepId: { name: id, in: path, required: true, schema: { type: string } }
    EvaluationId: { name: id, in: path, required: true, schema: { type: string } }
    ModelId: { name: id, in: path, required: true, schema: { type: string } }
    PolicySource:
      name: source
      in: query
      required: false
      description: "`final` (the policy stored at success) or `checkpoint` (compiled now from the latest checkpoint)"
      schema: { type: string, enum: [final, checkpoint], default: final }
  responses:
    Problem:
      description: A problem (RFC 9457)
      content:
        application/problem+json:
          schema: { $ref: "#/components/schemas/Problem" }
  schemas:
    Status:
      type: string
      enum: [queued, running, cancelling, succeeded, failed, cancelled]
    JobSpec:
      type: object
      required: [task, total_steps]
      additionalProperties: false
      properties:
        task: { type: string, enum: [cartpole, cartpole_swingup, pendulum, mountain_car, decoy, ant_beam, ant_ball_pole, biped_tightrope, ant_dribble, cheetah_flip, forward, velocity_tracking], description: "A name from /v1/tasks, or with `model` the template over it (forward, velocity_tracking)" }
        model:
          type: object
          nullable: true
          required: [id]
          additionalProperties: false
          description: "The tenant's model (POST /v1/models) that the template `task` is over; absent or null for a catalog task"
          properties:
            id: { type: string, description: "The model's id" }
            forward:
              type: object
              additionalProperties: false
              description: "The forward template (gymnasium v5 locomotion): reward terms forward, healthy, ctrl, speed (the goal term), contact"
              properties:
                frame_skip: { type: integer, minimum: 1, maximum: 100, default: 5 }
                torso: { type: string, nullable: true, description: "The body whose x velocity is the forward speed (default: the model's first body)" }
                healthy_z: { type: array, items: { type: number }, minItems: 2, maxItems: 2, nullable: true }
                healthy_pitch: { type: array, items: { type: number }, minItems: 2, maxItems: 2, nullable: true }
                healthy_state: { type: array, items: { type: number }, minItems: 2, maxItems: 2, nullable: true, description: "The range every observed coordinate and velocity must stay within (Hopper, Walker2d: [-100, 100])" }
                terminate_when_unhealthy: { type: boolean, default: true }
                reset_noise: { type: number, minimum: 0, default: 0.1 }
                target_speed: { type: number, exclusiveMinimum: true, minimum: 0, default: 1 }
                velocity_clip: { type: number, exclusiveMinimum: true, minimum: 0, nullable: true }
                contact_force_range: { type: array, items: { type: number }, minItems: 2, maxItems: 2, nullable: true, description: "Observe every body's external contact wrench (MuJoCo's cfrc_ext: torque, then force, world frame) clipped to this range, and charge their squares in the contact term (weight 5e-4; Ant-v5: [-1, 1]). Neither when absent" }
            velocity_tracking:
              type: object
              additionalProperties: false
              description: "The velocity_tracking template (legged-gym / IsaacLab): a commanded planar velocity and yaw rate per episode; goal terms lin_vel and yaw_rate, penalties lin_vel_z, ang_vel_xy, torque, joint_acceleration, action_rate; actions are joint position targets; the episode ends when the base touches anything"
              properties:
                frame_skip: { type: integer, minimum: 1, maximum: 100, default: 4 }
                torso: { type: string, nullable: true, description: "The base body (default: the model's first body)" }
                lin_vel_x: { type: array, items: { type: number }, minItems: 2, maxItems: 2, default: [-1, 1], description: "The commanded forward velocity's range (m/s, base frame)" }
                lin_vel_y: { type: array, items: { type: number }, minItems: 2, maxItems: 2, default: [-1, 1], description: "The commanded sideways velocity's range (m/s)" }
                yaw_rate: { type: array, items: { type: number }, minItems: 2, maxItems: 2, default: [-1, 1], description: "The commanded yaw rate's range (rad/s)" }
                tracking_std: { type: number, exclusiveMinimum: true, minimum: 0, default: 0.5 }
                stiffness: { type: number, exclusiveMinimum: true, minimum: 0, default: 25, description: "The PD servos' stiffness on motor actuators (N m/rad or N/m)" }
                damping: { type: number, minimum: 0, default: 0.5, description: "The PD servos' damping on motor actuators" }
                terminate_on_base_contact: { type: boolean, default: true }
                reset_noise: { type: number, minimum: 0, default: 0.1 }
        task_params:
          type: object
          additionalProperties: false
          properties:
            episode_length: { type: integer, minimum: 1, nullable: true }
            weights: { type: object, additionalProperties: { type: number } }
            action_costs: { type: string, enum: [policy_output, clipped], default: policy_output, description: "What the action penalties (control, torque, energy terms) are charged on: the policy's raw output before clipping (IsaacLab's, the default), or the action clipped to its bounds" }
        algorithm: { type: string, enum: [ppo, sac], default: ppo }
        action_space:
          type: object
          required: [type]
          properties:
            type: { type: string, enum: [continuous, discrete] }
            bins: { type: integer, minimum: 2, maximum: 255, default: 11 }
        exploration:
          type: object
          required: [type]
          description: "gage (sigma0, lambda, delta_z0, delta_z1, logit_l2, alpha_mean, floor), entropy (coef), rnd (PPO only: weight, extrinsic_coef, weight_schedule, state_indices, predictor_hidden, target_hidden, num_outputs, learning_rate, state_normalization, reward_normalization), maxinfo (SAC only: ensemble_size, ensemble_hidden, learning_rate, temperature_lr, initial_temperature, temperature, learn_rewards, normalize_info_gain), or none"
          properties:
            type: { type: string, enum: [gage, entropy, rnd, maxinfo, none] }
            sigma0: { type: number, exclusiveMinimum: true, minimum: 0, nullable: true }
            lambda: { type: number, minimum: 0, maximum: 1 }
            delta_z0: { type: number, default: -4 }
            delta_z1: { type: number, default: -15 }
            logit_l2: { type: number, minimum: 0, default: 0.01 }
            alpha_mean: { type: number, minimum: 0, default: 0.01 }
            floor: { type: string, enum: [adaptive, constant, linear], default: adaptive, description: "gage: how the floor moves. adaptive: eqs. 2 and 5 at the tracked goal achievement (GAGE). The controls: constant holds the g = 0 floor (sigma0, delta_z0) for the whole run; linear moves it as if g rose evenly from 0 to 1 over total_steps." }
            coef: { type: number, minimum: 0, nullable: true }
            weight: { type: number, minimum: 0, default: 1, description: "rnd: intrinsic reward weight (table 4), times the task's reward scale" }
            extrinsic_coef: { type: number, minimum: 0, default: 2, description: "rnd: factor on the task's reward (table 4)" }
            weight_schedule:
              type: object
              nullable: true
              required: [mode]
              description: "rnd: rsl_rl's schedule over vector steps"
              properties:
                mode: { type: string, enum: [constant, step, linear] }
                initial_step: { type: integer, minimum: 0 }
                final_step: { type: integer, minimum: 0 }
                final_value: { type: number, minimum: 0 }
            state_indices: { type: array, nullable: true, minItems: 1, items: { type: integer, minimum: 0 }, description: "rnd: the observation entries the networks see (all by default)" }
            predictor_hidden: { type: array, nullable: true, minItems: 1, items: { type: integer, minimum: 1, maximum: 4096 } }
            target_hidden: { type: array, nullable: true, minItems: 1, items: { type: integer, minimum: 1, maximum: 4096 } }
            num_outputs: { type: integer, minimum: 1, maximum: 1024, default: 1 }
            learning_rate: { type: number, exclusiveMinimum: true, minimum: 0, description: "rnd: the predictor's Adam rate (default 0.001); maxinfo: the ensemble's (default 0.0005, table 5)" }
            state_normalization: { type: boolean, default: false }
            reward_normalization: { type: boolean, default: true }
            ensemble_size: { type: integer, minimum: 2, maximum: 32, default: 5, description: "maxinfo: members of the dynamics ensemble" }
            ensemble_hidden: { type: array, minItems: 1, items: { type: integer, minimum: 1, maximum: 4096 }, default: [256, 256], description: "maxinfo: each member's hidden layers (ReLU)" }
            temperature_lr: { type: number, exclusiveMinimum: true, minimum: 0, default: 0.0005, description: "maxinfo: learning rate of log beta, the information-gain temperature (table 5)" }
            initial_temperature: { type: number, exclusiveMinimum: true, minimum: 0, default: 1, description: "maxinfo: beta before tuning" }
            temperature: { type: number, minimum: 0, nullable: true, description: "maxinfo: a fixed beta instead of the automatic trade-off" }
            learn_rewards: { type: boolean, default: true, description: "maxinfo: the members predict the reward too" }
            normalize_info_gain: { type: boolean, default: true, description: "maxinfo: standardize the information gain by its running mean and sd" }
        goal:
          type: object
          nullable: true
          required: [source]
          properties:
            source: { type: string, enum: [goal_terms, target_return] }
            g_hat: { type: number, exclusiveMinimum: true, minimum: 0 }
        total_steps: { type: integer, minimum: 1 }
        seed: { type: integer, minimum: 0, default: 0 }
        num_envs: { type: integer, minimum: 1, maximum: 65536, default: 1024 }
        ppo: { type: object, description: "PPO hyper-parameters (paper table 4 defaults); every field in docs/spec.md" }
        sac: { type: object, description: "SAC hyper-parameters (paper table 5 defaults); every field in docs/spec.md" }
        max_attempts:
          type: integer
          nullable: true
          minimum: 1
          maximum: 100
          description: "Attempts in a row that may die (lease expired) before storing a checkpoint, after which the job fails; an attempt that stores one does not count. The server's default (--max-attempts, 3) when absent."
    Job:
      type: object
      required: [id, status, task, attempt, max_attempts, stalled_attempts, created_at, spec]
      properties:
        id: { type: string }
        status: { $ref: "#/components/schemas/Status" }
        task: { type: string }
        attempt: { type: integer }
        max_attempts: { type: integer, description: "Attempts in a row that may end without storing a checkpoint" }
        stalled_attempts: { type: integer, description: "Attempts in a row that have ended so; reset by every stored checkpoint" }
        created_at: { type: integer, description: "Unix milliseconds" }
        started_at: { type: integer, nullable: true }
        finished_at: { type: integer, nullable: true }
        spec: { $ref: "#/components/schemas/JobSpec" }
        sweep_id: { type: string, nullable: true, description: "The sweep this job is a child of" }
        configuration: { type: integer, nullable: true, description: "Its configuration (grid point) in that sweep" }
        progress:
          $ref: "#/components/schemas/Progress"
        error:
          type: object
          nullable: true
          required: [code, message]
          properties:
            code:
              type: string
              enum: [invalid_spec, invalid_model, model_missing, resource_limit, bad_checkpoint, non_finite, train_error, checkpoint_failed, export_failed, lease_expired, panicked]
              description: "Why the job failed: the spec does not build a trainer; its model no longer loads, or is no longer stored; its memory estimate is above the worker's budget; its checkpoint does not decode; a loss or output became NaN or infinite; training failed otherwise; the checkpoint or the policy module could not be made; max_attempts attempts in a row ended without a checkpoint; the worker's code panicked"
            message: { type: string }
    Progress:
      type: object
      nullable: true
      properties:
        env_steps: { type: integer }
        total_steps: { type: integer }
        episode_return: { type: number, nullable: true }
        goal_achievement: { type: number, nullable: true }
        g: { type: number, nullable: true }
        sigma: { type: number, nullable: true }
        steps_per_second: { type: number, nullable: true }
        eta_seconds: { type: number, nullable: true }
    JobPage:
      type: object
      required: [jobs, has_more]
      properties:
        jobs: { type: array, items: { $ref: "#/components/schemas/Job" } }
        has_more: { type: boolean }
        next_cursor: { type: string, nullable: true }
    SweepSpec:
      type: object
      required: [name, base, seeds]
      additionalProperties: false
      properties:
        name: { type: string, minLength: 1 }
        base: { $ref: "#/components/schemas/JobSpec" }
        grid:
          type: object
          description: "Dotted paths into the spec (`exploration.sigma0`, `task_params.weights.torque`, or a whole `exploration`) to the values to try, in the order written: configuration 0 takes every entry's first value, the last entry varies fastest. At most 500 children in all."
          additionalProperties: { type: array, minItems: 1, items: {} }
        seeds:
          description: "A list of distinct seeds, or a count n (seeds 1..n); at most 100"
          oneOf:
            - { type: array, minItems: 1, maxItems: 100, items: { type: integer, minimum: 0 } }
            - { type: integer, minimum: 1, maximum: 100 }
        success:
          type: object
          nullable: true
          required: [metric, at_least]
          additionalProperties: false
          description: What counts as a success for one child (its final value of the metric), for the success fraction
          properties:
            metric: { type: string }
            at_least: { type: number }
        policy_success:
          type: object
          nullable: true
          required: [metric, at_least]
          additionalProperties: false
          description: What counts as a success for a child's policy module run deterministically (10 episodes, seed 0), for the policy success fraction
          properties:
            metric: { type: string, enum: [policy_return, policy_goal_achievement] }
            at_least: { type: number }
        metrics:
          type: array
          description: "Training metrics summarized beside the return and goal achievement (e.g. sigma_mean, sigma_lb, sigma_clamp_fraction), by the final value or, with `over: run`, by the mean over all logged rows"
          items:
            type: object
            required: [name]
            additionalProperties: false
            properties:
              name: { type: string, minLength: 1 }
              over: { type: string, enum: [final, run], default: final }
        steps_to:
          type: array
          description: "Per rule, the environment steps of each child's first logged row whose metric is at least the threshold: a number, or \"c0\" for configuration 0's mean final value (the paper's figure 5: steps to reach SAC's final return)"
          items:
            type: object
            required: [metric, at_least]
            additionalProperties: false
            properties:
              metric: { type: string, minLength: 1 }
              at_least:
                oneOf:
                  - { type: number }
                  - { type: string, enum: [c0] }
        hypotheses:
          type: array
          description: "The comparisons the sweep is run to make, fixed before it runs: configuration against another on one summary metric (two-sided Mann-Whitney U). `gage sweep` adjusts the p-values of every file's hypotheses together (Holm) in hypotheses.csv; the service checks and keeps them with the sweep."
          items:
            type: object
            required: [name, metric, configuration, against]
            additionalProperties: false
            properties:
              name: { type: string, minLength: 1 }
              metric: { type: string }
              configuration: { type: integer, minimum: 0 }
              against: { type: integer, minimum: 0 }
    ChildCounts:
      type: object
      required: [total, queued, running, cancelling, succeeded, failed, cancelled]
      properties:
        total: { type: integer }
        queued: { type: integer }
        running: { type: integer }
        cancelling: { type: integer }
        succeeded: { type: integer }
        failed: { type: integer }
        cancelled: { type: integer }
    MetricSummary:
      type: object
      required: [metric, seeds, mean, sd, ci_low, ci_high]
      properties:
        metric: { type: string, description: "episode_return and goal_achievement (training's final values), the sweep's further metrics, policy_return and policy_goal_achievement (the policy module run deterministically)" }
        seeds: { type: integer, description: Finished seeds with a value }
        mean: { type: number, nullable: true }
        sd: { type: number, nullable: true, description: Sample standard deviation over seeds }
        ci_low: { type: number, nullable: true, description: "Percentile bootstrap 95 % interval of the mean (10,000 resamples, fixed seed)" }
        ci_high: { type: number, nullable: true }
        u_vs_c0: { type: number, nullable: true, description: "Mann-Whitney U against configuration 0 (absent for configuration 0)" }
        p_vs_c0: { type: number, nullable: true, description: Its two-sided p-value }
    StepsToSummary:
      type: object
      required: [metric, threshold, seeds, reached, median, ci_low, ci_high]
      properties:
        metric: { type: string }
        threshold: { type: number, nullable: true, description: "The threshold applied (configuration 0's mean final value for c0)" }
        seeds: { type: integer, description: Finished seeds }
        reached: { type: integer, description: Of them, those whose metric reached the threshold }
        median: { type: number, nullable: true, description: "Median environment steps to the threshold, a seed that never reached it counting as the slowest; null when half or more never did" }
        ci_low: { type: number, nullable: true, description: Percentile bootstrap 95 % interval of the median }
        ci_high: { type: number, nullable: true }
        u_vs_c0: { type: number, nullable: true, description: "Mann-Whitney U (pairs in which this configuration took more steps, ties counting a half) against configuration 0" }
        p_vs_c0: { type: number, nullable: true, description: Its two-sided p-value }
    Configuration:
      type: object
      required: [configuration, values, finished, metrics, steps_to, jobs]
      properties:
        configuration: { type: integer }
        values:
          type: array
          items:
            type: object
            required: [path, value]
            properties:
              path: { type: string }
              value: {}
        finished: { type: integer, description: Children that succeeded and are summarized }
        success_fraction: { type: number, nullable: true }
        policy_success_fraction: { type: number, nullable: true }
        metrics: { type: array, items: { $ref: "#/components/schemas/MetricSummary" } }
        steps_to: { type: array, items: { $ref: "#/components/schemas/StepsToSummary" } }
        jobs:
          type: array
          items:
            type: object
            required: [id, seed, status]
            properties:
              id: { type: string }
              seed: { type: integer }
              status: { $ref: "#/components/schemas/Status" }
              progress: { $ref: "#/components/schemas/Progress" }
    Sweep:
      type: object
      required: [id, name, status, created_at, children, definitions, configurations, spec]
      properties:
        id: { type: string }
        name: { type: string }
        status: { $ref: "#/components/schemas/Status" }
        created_at: { type: integer, description: Unix milliseconds }
        children: { $ref: "#/components/schemas/ChildCounts" }
        definitions: { type: string, description: "How final values and the statistics are defined" }
        configurations: { type: array, items: { $ref: "#/components/schemas/Configuration" } }
        spec: { $ref: "#/components/schemas/SweepSpec" }
    SweepItem:
      type: object
      required: [id, name, status, created_at, children]
      properties:
        id: { type: string }
        name: { type: string }
        status: { $ref: "#/components/schemas/Status" }
        created_at: { type: integer }
        children: { $ref: "#/components/schemas/ChildCounts" }
    SweepPage:
      type: object
      required: [sweeps, has_more]
      properties:
        sweeps: { type: array, items: { $ref: "#/components/schemas/SweepItem" } }
        has_more: { type: boolean }
        next_cursor: { type: string, nullable: true }
    Event:
      type: object
      required: [seq, at, kind, detail]
      properties:
        seq: { type: integer }
        at: { type: integer }
        kind: { type: string }
        detail: { type: object }
    Task:
      type: object
      required: [name, observations, actions, reward_terms]
      properties:
        name: { type: string }
        description: { type: string }
        observations: { type: array, items: { type: object } }
        actions: { type: array, items: { type: object } }
        reward_terms: { type: array, items: { type: object } }
        episode_metrics: { type: array, items: { type: string } }
        default_episode_length: { type: integer }
        control_dt: { type: number }
        physics_substeps: { type: integer }
        reward_scale: { type: number }
        memory_per_env_bytes: { type: integer, description: "An upper estimate of one environment copy's memory, used by admission control" }
    Limits:
      type: object
      required: [max_job_memory_bytes, max_job_env_steps, max_job_update_flops, default_max_attempts, max_evaluation_episodes, max_recorded_episodes, max_module_bytes, evaluation_wall_seconds, max_recorded_steps, model, request_timeout_seconds, rate_limit]
      properties:
        max_job_memory_bytes: { type: integer, description: "A job's estimated peak memory" }
        max_job_env_steps: { type: integer, description: "A job's environment steps (PPO counts whole rollouts)" }
        max_job_update_flops: { type: number, description: "A job's floating-point operations in network updates" }
        default_max_attempts: { type: integer, description: "Attempts in a row that may die before storing a checkpoint, unless the spec sets max_attempts" }
        max_evaluation_episodes: { type: integer, description: Episodes one evaluation may run }
        max_recorded_episodes: { type: integer, description: Episodes one evaluation may record }
        max_module_bytes: { type: integer, description: Largest module an evaluation may upload }
        evaluation_wall_seconds: { type: integer, description: Wall-time limit of one evaluation attempt }
        max_recorded_steps: { type: integer, description: "Steps one evaluation may record (recorded episodes times their length)" }
        model:
          type: object
          description: What one uploaded model may hold
          required: [max_bytes, max_bodies, max_dof, max_triangles, max_step_micros]
          properties:
            max_bytes: { type: integer, description: "The files together" }
            max_bodies: { type: integer }
            max_dof: { type: integer, description: "Degrees of freedom (MuJoCo's nv)" }
            max_triangles: { type: integer, description: "Triangles over every mesh file" }
            max_step_micros: { type: integer, description: "Wall time of one physics step in microseconds, timed at upload (the mean of 20 steps from the initial pose, zero control, after 20 to warm up); a slower model is refused with a 422" }
        request_timeout_seconds: { type: integer, description: "Wall time of one request, headers and body included (the event stream exempt once open); past it a 408, or the connection closed while the headers are still coming" }
        rate_limit:
          type: object
          nullable: true
          description: "Requests each API key may make: a token bucket of `burst` refilled at `requests_per_second` (a key-less server's requests share one); more is a 429 (type /problems/rate-limited) with Retry-After. Health, readiness, /metrics, /openapi.yaml and the UI's files are never limited. null: no limit (gage serve --rate-limit N [--rate-burst B])."
          required: [requests_per_second, burst]
          properties:
            requests_per_second: { type: integer, minimum: 1 }
            burst: { type: integer, minimum: 1 }
    QuotaValues:
      type: object
      required: [queued_jobs, running_jobs, evaluations, models, stored_bytes]
      properties:
        queued_jobs: { type: integer, description: "Jobs waiting for a worker; past it a submission is a 429" }
        running_jobs: { type: integer, description: "Jobs training at once; workers leave the tenant's further jobs queued" }
        evaluations: { type: integer, description: "Evaluations queued or running; past it a submission is a 429" }
        models: { type: integer, description: "Models stored; past it an upload is a 403" }
        stored_bytes: { type: integer, description: "Bytes of checkpoints, policy modules, evaluations' modules and recordings, and models' files; past it an upload is a 403, and so is a job or evaluation submitted at it" }
    Usage:
      type: object
      required: [tenant, quotas, usage]
      properties:
        tenant: { type: string }
        quotas: { $ref: '#/components/schemas/QuotaValues' }
        usage: { $ref: '#/components/schemas/QuotaValues' }
    PolicyInfo:
      type: object
      required: [job_id, sha256, size_bytes, created_at, metadata]
      properties:
        job_id: { type: string }
        evaluation:
          type: object
          nullable: true
          description: "The final policy run deterministically in the sandbox on fixed episodes (absent for source=checkpoint)"
          properties:
            episodes: { type: integer }
            seed: { type: integer }
            mean_return: { type: number, nullable: true }
            mean_goal_achievement: { type: number, nullable: true }
        sha256: { type: string }
        size_bytes: { type: integer }
        created_at: { type: integer, description: Unix milliseconds }
        metadata:
          type: object
          description: The module's `gage.policy` section
          required: [abi_version, task, algorithm, action_space, spec, observations, actions, floor]
          properties:
            abi_version: { type: integer }
            task: { type: string }
            algorithm: { type: string, enum: [ppo, sac] }
            action_space: { type: object, description: "As in the spec: type continuous, or discrete with bins" }
            spec: { $ref: "#/components/schemas/JobSpec" }
            observations: { type: array, items: { type: object } }
            actions: { type: array, items: { type: object } }
            floor:
              type: object
              required: [g]
              properties:
                g: { type: number }
                sigma_lb: { type: number }
                delta_z_lb: { type: number }
                min_probability: { type: number }
            job_id: { type: string, nullable: true }
    ActRequest:
      type: object
      required: [observations]
      additionalProperties: false
      properties:
        observations:
          type: array
          minItems: 1
          maxItems: 4096
          items: { type: array, items: { type: number, format: float } }
        mode: { type: string, enum: [deterministic, stochastic], default: deterministic }
        seed: { type: integer, minimum: 0, maximum: 18446744073709551615, default: 0, description: "Seeds the module's sampler: any unsigned 64-bit integer, given to the module's seed(i64) bit for bit" }
        goal_achievement:
          type: number
          minimum: 0
          maximum: 1
          description: Moves the sampling floor to this goal achievement (default the one at export)
    ActResponse:
      type: object
      required: [actions, sha256]
      properties:
        actions: { type: array, items: { type: array, items: { type: number, format: float } } }
        sha256: { type: string, description: The module that computed them }
    EvaluationCreate:
      type: object
      required: [job_id]
      additionalProperties: false
      properties:
        job_id: { type: string }
        source: { type: string, enum: [final, checkpoint], default: final }
        task: { type: string, description: "Default: the job's task" }
        episodes: { type: integer, minimum: 1, default: 10 }
        seed: { type: integer, format: int64, minimum: 0, maximum: 9007199254740991, default: 0, description: "Seeds the episodes' initial states; episode i's module sampler gets seed + i (at most 2^53 - 1, which a browser reads exactly)" }
        mode: { type: string, enum: [deterministic, stochastic], default: deterministic }
        goal_achievement: { type: number, minimum: 0, maximum: 1, description: Moves the sampling floor to this goal achievement }
        task_params: { type: object, description: "Replaces the module's task parameters (episode_length, weights, action_costs)" }
        record: { type: integer, minimum: 0, default: 0, description: The first `record` episodes are recorded step by step }
    Evaluation:
      type: object
      required: [id, status, task, episodes, record, mode, seed, task_params, source, wall_seconds, sha256, attempt, created_at, recorded]
      properties:
        id: { type: string }
        status: { type: string, enum: [queued, running, succeeded, failed] }
        task: { type: string }
        episodes: { type: integer }
        record: { type: integer }
        mode: { type: string, enum: [deterministic, stochastic] }
        seed: { type: integer, format: int64 }
        goal_achievement: { type: number, nullable: true }
        task_params: { type: object }
        job_id: { type: string, nullable: true }
        source: { type: string, enum: [final, checkpoint, upload] }
        wall_seconds: { type: integer, description: The wall-time limit of one attempt }
        model_id: { type: string, nullable: true, description: "The model a template task is over: its scene is GET /v1/models/{id}/scene" }
        sha256: { type: string, description: The module evaluated }
        attempt: { type: integer }
        created_at: { type: integer, description: Unix milliseconds }
        started_at: { type: integer, nullable: true }
        finished_at: { type: integer, nullable: true }
        result:
          type: object
          nullable: true
          required: [mean_return, mean_goal_achievement, episodes]
          properties:
            mean_return: { type: number }
            mean_goal_achievement: { type: number }
            episodes: { type: array, items: { $ref: "#/components/schemas/EpisodeResult" } }
        recorded: { type: boolean, description: "Whether GET /v1/evaluations/{id}/recording has episodes" }
        error:
          type: object
          nullable: true
          required: [code, message]
          properties:
            code:
              type: string
              enum: [sandbox, wall_time_limit, non_finite_result, evaluation_failed, worker_lost, panicked]
              description: "Why the evaluation failed: the sandbox refused or stopped the module; it ran past its wall-time limit; an episode's result was not finite; it failed otherwise; its worker stopped answering too many times; the worker's code panicked"
            message: { type: string }
    ModelPage:
      type: object
      required: [models, has_more]
      properties:
        models: { type: array, items: { $ref: "#/components/schemas/Model" } }
        has_more: { type: boolean }
        next_cursor: { type: string, nullable: true }
    Model:
      type: object
      required: [id, name, main, files, bytes, created_at, summary]
      properties:
        id: { type: string, description: "sha256 over the files' paths and contents" }
        name: { type: string, nullable: true }
        main: { type: string, description: The description's path }
        files: { type: array, items: { type: string } }
        bytes: { type: integer }
        created_at: { type: integer, description: Milliseconds since the Unix epoch }
        summary:
          type: object
          required: [id, name, format, timestep, gravity, total_mass, dof, bodies, joints, actuators]
          properties:
            id: { type: string }
            name: { type: string, nullable: true }
            format: { type: string, enum: [mjcf, urdf] }
            timestep: { type: number, description: Seconds per physics step }
            gravity: { type: array, items: { type: number } }
            total_mass: { type: number, description: kg }
            dof: { type: integer, description: "Degrees of freedom (MuJoCo's nv)" }
            bodies:
              type: array
              items:
                type: object
                properties:
                  name: { type: string, nullable: true }
                  parent: { type: string, nullable: true }
                  mass: { type: number }
            joints:
              type: array
              items:
                type: object
                properties:
                  name: { type: string, nullable: true }
                  body: { type: string, nullable: true }
                  kind: { type: string, enum: [free, ball, hinge, slide] }
                  range: { type: array, items: { type: number }, nullable: true }
                  axis: { type: array, items: { type: number } }
            actuators:
              type: array
              items:
                type: object
                properties:
                  name: { type: string }
                  kind: { type: string, enum: [motor, position, general] }
                  transmission:
                    type: string
                    enum: [joint, tendon]
                    description: What the actuator acts through; `joint` names the joint or the fixed tendon.
                  joint: { type: string }
                  ctrl_range: { type: array, items: { type: number } }
                  gear: { type: number }
    EvaluationPage:
      type: object
      required: [evaluations, has_more]
      properties:
        evaluations: { type: array, items: { $ref: "#/components/schemas/Evaluation" } }
        has_more: { type: boolean }
        next_cursor: { type: string, nullable: true }
    EpisodeResult:
      type: object
      required: [return, goal_achievement, length, terminated, metrics]
      properties:
        return: { type: number }
        goal_achievement: { type: number }
        length: { type: integer }
        terminated: { type: boolean, description: The episode ended by failure, not by time-out }
        metrics: { type: object, additionalProperties: { type: number }, description: "The task's episode metrics, e.g. gym_return" }
    Recording:
      type: object
      required: [task, term_names, episodes]
      properties:
        task: { type: string }
        term_names: { type: array, items: { type: string } }
        sampling:
          type: object
          nullable: true
          properties:
            mode: { type: string, enum: [deterministic, stochastic] }
            seed: { type: integer, format: int64 }
            goal_achievement: { type: number, nullable: true }
        episodes:
          type: array
          items:
            type: object
            required: [result, steps]
            properties:
              result: { $ref: "#/components/schemas/EpisodeResult" }
              steps: { type: array, items: { $ref: "#/components/schemas/RecordedStep" } }
    RecordedStep:
      type: object
      required: [observation, action, reward, terms, poses]
      properties:
        observation: { type: array, items: { type: number, format: float } }
        action: { type: array, items: { type: number, format: float }, description: "The module's action, in the task's units" }
        reward: { type: number }
        terms: { type: array, items: { type: number }, description: "Each reward term's share of the reward, in term_names order" }
        poses: { type: array, items: { $ref: "#/components/schemas/Pose" }, description: "Every body's pose at the observation, in the scene's order" }
    Pose:
      type: array
      description: "[x, y, z, qx, qy, qz, qw], y up"
      items: { type: number }
      minItems: 7
      maxItems: 7
    Scene:
      type: object
      required: [task, up, bodies]
      properties:
        task: { type: string }
        up: { type: array, items: { type: number }, description: "The world's up axis: [0, 1, 0] for the catalog's tasks, [0, 0, 1] for a model's" }
        bodies:
          type: array
          items:
            type: object
            required: [fixed, parts, pose]
            properties:
              fixed: { type: boolean }
              pose: { $ref: "#/components/schemas/Pose" }
              parts:
                type: array
                items:
                  type: object
                  required: [shape, translation, rotation]
                  properties:
                    shape:
                      type: object
                      required: [type]
                      description: "cuboid (half_extents), ball (radius), capsule (a, b, radius), cylinder along y (half_height, radius), half_space (normal: the ground below the plane through the part's origin) or mesh (vertices, triangles), in the part's frame"
                      properties:
                        type: { type: string, enum: [cuboid, ball, capsule, cylinder, half_space, mesh] }
                        half_extents: { type: array, items: { type: number } }
                        radius: { type: number }
                        a: { type: array, items: { type: number } }
                        b: { type: array, items: { type: number } }
                        half_height: { type: number }
                        normal: { type: array, items: { type: number } }
                        vertices: { type: array, items: { type: array, items: { type: number } } }
                        triangles: { type: array, items: { type: array, items: { type: integer } } }
                    translation: { type: array, items: { type: number } }
                    rotation: { type: array, items: { type: number }, description: "[qx, qy, qz, qw]" }
    Problem:
      type: object
      required: [type, title, status, detail]
      properties:
        type: { type: string }
        title: { type: string }
        status: { type: integer }
        detail: { type: string }
        quota: { type: string, enum: [queued_jobs, running_jobs, evaluations, models, stored_bytes], description: "A refusal by a quota (type /problems/quota-exceeded): which one; a 429 with Retry-After for one that frees itself as work finishes, a 403 for models and stored bytes" }
        limit: { type: integer, description: "With `quota`: the tenant's quota" }
        usage: { type: integer, description: "With `quota`: what the tenant has" }
        requested: { type: integer, description: "With `quota`: what the request would have added (0 for a job at its stored-bytes quota: what a job will store is not known before it trains)" }
        errors:
          type: array
          items:
            type: object
            required: [field, message]
            properties:
              field: { type: string }
              message: { type: string }
