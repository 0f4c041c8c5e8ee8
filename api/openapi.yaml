openapi: 3.0.3
info:
  title: soilbin service
  version: "1"
  description: |
    Jobs that run soilbin scenarios on a shared worker pool (`soilbin serve`).
    Job states: queued, running, done, failed (with `reason`), cancelled.
    Every error is JSON `{error, field, allowed}` with a 4xx or 5xx status.
    With tokens (`--tokens FILE` or `SOILBIN_TOKENS`), every `/api/jobs` route needs
    `Authorization: Bearer TOKEN` (401 without a valid one); `/api/health`, `/api/examples`
    and the page are open. Without tokens (loopback only, unless `--allow-anonymous`), all
    jobs belong to the owner named in the body, or `local`.
servers:
  - url: http://127.0.0.1:8080
security:
  - bearer: []
  - {}
paths:
  /api/jobs:
    post:
      summary: Submit a job
      description: |
        Checked before it is queued: the JSON, the scenario's fields and ranges, the files it
        names (relative paths inside the data directory's `inputs/`, no `..`), the operator's
        ball and step limits (for each run of a sweep, each grid point of a calibration, each
        row of a loop's data with the adequacy check's halved and doubled knobs), a study's
        measured data (CSV and sidecar, inline) and the owner's queue and disk limits.
        Nothing is stored for a rejected job.
      operationId: submitJob
      requestBody:
        required: true
        content:
          application/json:
            schema: {$ref: "#/components/schemas/JobRequest"}
      responses:
        "201":
          description: Queued
          headers:
            Location:
              description: The job's URL
              schema: {type: string}
          content:
            application/json:
              schema: {$ref: "#/components/schemas/Submitted"}
        "400": {$ref: "#/components/responses/Error"}
        "401": {$ref: "#/components/responses/Error"}
        "403": {$ref: "#/components/responses/Error"}
        "413": {$ref: "#/components/responses/Error"}
        "422": {$ref: "#/components/responses/Error"}
        "429": {$ref: "#/components/responses/Error"}
        "507": {$ref: "#/components/responses/Error"}
    get:
      summary: List jobs
      operationId: listJobs
      parameters:
        - {name: owner, in: query, schema: {type: string}, description: Only this owner's jobs}
        - name: state
          in: query
          schema: {$ref: "#/components/schemas/JobState"}
          description: Only jobs in this state
        - {name: limit, in: query, schema: {type: integer, minimum: 0}, description: "At most this many, newest first (default: all, oldest first)"}
      responses:
        "200":
          description: The jobs
          content:
            application/json:
              schema:
                type: object
                required: [jobs, count]
                properties:
                  jobs: {type: array, items: {$ref: "#/components/schemas/Job"}}
                  count: {type: integer}
        "400": {$ref: "#/components/responses/Error"}
        "401": {$ref: "#/components/responses/Error"}
  /api/jobs/{id}:
    parameters:
      - $ref: "#/components/parameters/id"
    get:
      summary: One job
      operationId: getJob
      responses:
        "200":
          description: The job
          content:
            application/json:
              schema: {$ref: "#/components/schemas/Job"}
        "400": {$ref: "#/components/responses/Error"}
        "401": {$ref: "#/components/responses/Error"}
        "404": {$ref: "#/components/responses/Error"}
    delete:
      summary: Cancel a queued or running job
      description: The run stops within a second; with tokens, only the job's owner may cancel it.
      operationId: cancelJob
      responses:
        "200":
          description: The cancelled job
          content:
            application/json:
              schema: {$ref: "#/components/schemas/Job"}
        "400": {$ref: "#/components/responses/Error"}
        "401": {$ref: "#/components/responses/Error"}
        "403": {$ref: "#/components/responses/Error"}
        "404": {$ref: "#/components/responses/Error"}
        "409": {$ref: "#/components/responses/Error"}
  /api/jobs/{id}/events:
    parameters:
      - $ref: "#/components/parameters/id"
      - {name: access_token, in: query, schema: {type: string}, description: "The API token, for clients that cannot send headers (EventSource)"}
    get:
      summary: Live events (server-sent events)
      description: |
        Events: `state` (the Job, first on connecting and on every change; between a sweep's
        or a study's turns with `sub_runs: {done, total}`), `progress` (`{id, stage, step,
        time_s, percent, eta_s, draft_n, vertical_n, bonds_broken, ke_j}`; a calibration or a
        loop adds `runs_done`, `runs_total`, `runs_executed` and `message`), `forces` (`{id,
        time_s, draft_n, vertical_n, bonds_broken}`, once per recorded row of a run), then
        `done` (`{id, state, summary, result, timeseries, files}`; a study has no
        `timeseries`) or `failed` (`{id, state, reason, summary}`); a cancelled job ends with
        its `state`. A client that
        connects late gets the current state (and a running job's last progress) first; the
        stream ends after the last event.
      operationId: jobEvents
      responses:
        "200":
          description: An event stream
          content:
            text/event-stream:
              schema: {type: string}
        "400": {$ref: "#/components/responses/Error"}
        "401": {$ref: "#/components/responses/Error"}
        "404": {$ref: "#/components/responses/Error"}
  /api/jobs/{id}/result:
    parameters:
      - $ref: "#/components/parameters/id"
    get:
      summary: The job's result document
      description: "result.json of a run or a sweep (api/result.schema.json), calibration.json of a calibration, report.json of a loop"
      operationId: getResult
      responses:
        "200":
          description: result.json
          content:
            application/json:
              schema: {type: object}
        "400": {$ref: "#/components/responses/Error"}
        "401": {$ref: "#/components/responses/Error"}
        "404": {$ref: "#/components/responses/Error"}
  /api/jobs/{id}/timeseries.csv:
    parameters:
      - $ref: "#/components/parameters/id"
    get:
      summary: The time series
      operationId: getTimeseries
      responses:
        "200":
          description: timeseries.csv (a header with units, one row per recorded step)
          content:
            text/csv:
              schema: {type: string}
        "400": {$ref: "#/components/responses/Error"}
        "401": {$ref: "#/components/responses/Error"}
        "404": {$ref: "#/components/responses/Error"}
  /api/jobs/{id}/files:
    parameters:
      - $ref: "#/components/parameters/id"
    get:
      summary: The files of the job's result folder
      operationId: listFiles
      responses:
        "200":
          description: The listing
          content:
            application/json:
              schema:
                type: object
                required: [id, state, files]
                properties:
                  id: {type: string, format: uuid}
                  state: {$ref: "#/components/schemas/JobState"}
                  files:
                    type: array
                    items:
                      type: object
                      required: [name, bytes, content_type, url]
                      properties:
                        name: {type: string, example: plots/forces.svg}
                        bytes: {type: integer}
                        content_type: {type: string}
                        url: {type: string}
        "400": {$ref: "#/components/responses/Error"}
        "401": {$ref: "#/components/responses/Error"}
        "404": {$ref: "#/components/responses/Error"}
  /api/jobs/{id}/files/{name}:
    parameters:
      - $ref: "#/components/parameters/id"
      - name: name
        in: path
        required: true
        description: A name from the listing (it may contain `/`, e.g. `vtk/balls.pvd`); any other name is 404
        schema: {type: string}
    get:
      summary: One file of the result folder (SVG plots, VTK frames, CSV, JSON)
      operationId: getFile
      responses:
        "200":
          description: The file, with its content type
          content:
            image/svg+xml: {schema: {type: string}}
            application/xml: {schema: {type: string}}
            text/csv: {schema: {type: string}}
            application/json: {schema: {type: object}}
        "400": {$ref: "#/components/responses/Error"}
        "401": {$ref: "#/components/responses/Error"}
        "404": {$ref: "#/components/responses/Error"}
  /api/health:
    get:
      summary: Liveness, queue and limits
      operationId: health
      security: [{}]
      responses:
        "200":
          description: The service is up
          content:
            application/json:
              schema:
                type: object
                required: [status, version, workers, queued, running, auth, limits, kinds]
                properties:
                  status: {type: string, enum: [ok]}
                  version: {type: string}
                  workers: {type: integer}
                  threads_per_worker: {type: integer}
                  queued: {type: integer}
                  running: {type: integer}
                  auth: {type: string, enum: [tokens, anonymous]}
                  uptime_s: {type: number}
                  limits: {type: object}
                  kinds: {type: array, items: {type: string}}
  /api/examples:
    get:
      summary: The example scenarios, ready to submit
      operationId: examples
      security: [{}]
      responses:
        "200":
          description: The examples
          content:
            application/json:
              schema:
                type: object
                required: [examples]
                properties:
                  examples:
                    type: array
                    items:
                      type: object
                      required: [name, kind, description, scenario]
                      properties:
                        name: {type: string, example: settle-box}
                        kind: {type: string, enum: [run, sweep]}
                        description: {type: string}
                        scenario: {type: object, description: "A run's scenario, or a sweep document with its base inline"}
  /:
    get:
      summary: The page (submit, queue, live progress, results)
      operationId: page
      security: [{}]
      responses:
        "200":
          description: index.html
          content:
            text/html: {schema: {type: string}}
  /app.js:
    get:
      summary: The page's script
      operationId: pageScript
      security: [{}]
      responses:
        "200":
          description: app.js
          content:
            text/javascript: {schema: {type: string}}
  /style.css:
    get:
      summary: The page's style sheet
      operationId: pageStyle
      security: [{}]
      responses:
        "200":
          description: style.css
          content:
            text/css: {schema: {type: string}}
components:
  securitySchemes:
    bearer:
      type: http
      scheme: bearer
  parameters:
    id:
      name: id
      in: path
      required: true
      description: The job id (a UUID; anything else is 400)
      schema: {type: string, format: uuid}
  responses:
    Error:
      description: An error
      content:
        application/json:
          schema: {$ref: "#/components/schemas/Error"}
  schemas:
    Error:
      type: object
      required: [error, field, allowed]
      properties:
        error: {type: string, description: What went wrong}
        field:
          type: string
          nullable: true
          description: "The offending field as a dotted path (`kind`, `scenario.soil.packing.radius_m.min`, `body`, `id`)"
        allowed:
          nullable: true
          description: What is allowed instead (a range as text, or a list of values)
    JobKind:
      type: string
      enum: [run, sweep, calibration, loop]
    JobState:
      type: string
      enum: [queued, running, done, failed, cancelled]
    JobRequest:
      oneOf:
        - $ref: "#/components/schemas/RunRequest"
        - $ref: "#/components/schemas/SweepRequest"
        - $ref: "#/components/schemas/CalibrationRequest"
        - $ref: "#/components/schemas/LoopRequest"
      discriminator:
        propertyName: kind
    RunRequest:
      type: object
      additionalProperties: false
      required: [kind, scenario]
      properties:
        kind: {type: string, enum: [run]}
        owner: {$ref: "#/components/schemas/Owner"}
        scenario:
          type: object
          description: "A scenario, as a scenario file holds it (unknown fields are rejected): `$defs/Scenario` of the JSON Schema api/scenario.schema.json (`soilbin schema`)"
        seed:
          type: integer
          minimum: 0
          description: Overrides the scenario's packing seed
    SweepRequest:
      type: object
      additionalProperties: false
      required: [kind, vary]
      description: |
        A sweep file's content (as `soilbin run` takes it) plus `owner` and `seed`: one job for
        limits and fairness. Its sub-runs are dispatched one at a time through the fair queue,
        interleaved with other owners' jobs; sub-runs finished before a restart are kept. The
        combined result.json has `points[i] = {params, status, summary, runs}`.
      properties:
        kind: {type: string, enum: [sweep]}
        owner: {$ref: "#/components/schemas/Owner"}
        seed: {type: integer, minimum: 0, description: "The base seed (replicate r uses seed + r)"}
        name: {type: string}
        base: {type: object, description: "The base scenario, inline (`$defs/Scenario` of api/scenario.schema.json)"}
        base_path: {type: string, description: "Or a file in the data directory's inputs/ (relative, no `..`)"}
        vary:
          type: object
          description: "Parameter path (`tools.0.preset.depth_m`) -> list of values"
          additionalProperties: {type: array}
        combine: {type: string, enum: [grid, zip]}
        replicates: {type: integer, minimum: 1, maximum: 100}
    Measured:
      type: object
      additionalProperties: false
      required: [csv]
      description: |
        A measured data set inline (contracts.md, "Measured data"): the CSV's text with
        unit-suffixed columns, and its sidecar. Errors name `measured.csv` (with the line and
        column in the message) or `measured.sidecar.<field>`; at most 200 rows.
      properties:
        csv: {type: string, example: "depth_m,speed_m_s,draft_n,draft_n_sd\n0.02,0.5,3.0,0.4\n"}
        sidecar:
          description: The sidecar (tool, soil, units, source, sd, ranges, notes) as an object (its schema is api/sidecar.schema.json), or its JSON text
          oneOf:
            - {$ref: "sidecar.schema.json"}
            - {type: string}
    CalibrationRequest:
      type: object
      additionalProperties: false
      required: [kind, scenario, measured]
      description: |
        `soilbin calibrate` as a job: kn (= ks) [N/m] x kn_bar (= ks_bar) [Pa/m] on a grid,
        `seeds` packing seeds per point (`seed`, `seed + 1`, ...; `seed` 1 by default, as the
        command line), each run a cone penetrometer on its own bed. One job for limits and
        fairness; its runs go through the fair queue a batch at a time (as many runs as a
        worker has threads), and runs finished before a restart are kept in the job's
        `memo/` folder. The result is `calibration.json` (also `GET /api/jobs/{id}/result`),
        `calibration.md` and `plots/error_surface.svg`, as the command line writes them; the
        job's summary gives the best point and its error.
      properties:
        kind: {type: string, enum: [calibration]}
        owner: {$ref: "#/components/schemas/Owner"}
        seed: {type: integer, minimum: 0, description: The first packing seed (default 1)}
        scenario: {type: object, description: "The base scenario: a cone_penetrometer preset first, parallel bonds, a generated bed"}
        measured:
          allOf: [{$ref: "#/components/schemas/Measured"}]
          description: A cone_index_kpa row (a depth or a band); the sidecar is optional here (without it, no sd column)
        kn: {type: array, items: {type: number, exclusiveMinimum: 0}, minItems: 1, maxItems: 20, description: "Ball stiffnesses [N/m] (default 5 from 5e3 to 5e4)"}
        kn_bar: {type: array, items: {type: number, exclusiveMinimum: 0}, minItems: 1, maxItems: 20, description: "Bond stiffnesses [Pa/m] (default 8 from 1e2 to 1e9)"}
        seeds: {type: integer, minimum: 1, maximum: 16, description: "Packing seeds per grid point (default 2); at most 1000 runs in all"}
        fidelity: {$ref: "#/components/schemas/Fidelity"}
    LoopRequest:
      type: object
      additionalProperties: false
      required: [kind, scenario, measured]
      description: |
        `soilbin loop` as a job: the residual between the measured data and the base model,
        the missing effect, the error before and after. One job for limits and fairness; its
        DEM runs go through the fair queue a batch at a time, and runs finished before a
        restart are kept. The result is `report.json` (also `GET /api/jobs/{id}/result`),
        `report.md` and `plots/`, as the command line writes them; the job's summary gives
        the verdict.
      properties:
        kind: {type: string, enum: [loop]}
        owner: {$ref: "#/components/schemas/Owner"}
        seed: {type: integer, minimum: 0, description: "The first packing seed (seeds seed, seed + 1, ...; default 1)"}
        scenario: {type: object, description: "The base scenario: a rolling_tine, blade or cone_penetrometer preset first, a generated bed"}
        measured: {$ref: "#/components/schemas/Measured"}
        fidelity: {$ref: "#/components/schemas/Fidelity"}
        options:
          type: object
          additionalProperties: false
          description: The loop's settings (a subset of its options; the rest as the command line)
          properties:
            seeds: {type: integer, minimum: 2, maximum: 16, description: "Packing seeds (default 3)"}
            trace_seeds: {type: integer, minimum: 1, description: "Seeds the signatures and the fit run on (at most `seeds`; default all)"}
            adequacy_seeds: {type: integer, minimum: 1, description: "Seeds the adequacy check's halved and doubled knobs run on (at most `seeds`; default all)"}
            split:
              type: object
              description: "The held-out rule: {kind: every_kth, k, offset} (default k 3, offset 1), {kind: depth_block, from_m, to_m} or {kind: none}"
            effects:
              type: array
              minItems: 1
              items: {type: string, enum: [depth_gradient, rolling_resistance, tool_adhesion, cohesion, contact_damping, rolling_slip, offset_angle]}
            knobs:
              type: array
              description: "Numerical knobs the adequacy check halves and doubles (default every knob the tool has; [] for none)"
              items: {type: string, enum: [bin_width, particle_size, pass_length]}
            calibrated_parameters: {type: integer, minimum: 0, maximum: 20}
            null_draws: {type: integer, minimum: 100, maximum: 100000}
            max_fit_evaluations: {type: integer, minimum: 3, maximum: 20}
            probe_escalations: {type: integer, minimum: 0, maximum: 4}
    Fidelity:
      type: string
      enum: [default, study, coarse, test]
      description: "As `soilbin loop --fidelity` (default `default`, the base as given)"
    Owner:
      type: string
      description: "Without tokens: the owner to queue under (default `local`). With tokens: the token's owner or absent (403 otherwise)."
    Submitted:
      type: object
      required: [id, location]
      properties:
        id: {type: string, format: uuid}
        location: {type: string, example: /api/jobs/67e55044-10b1-426f-9247-bb680e5fe0c8}
        state: {$ref: "#/components/schemas/JobState"}
        position: {type: integer, nullable: true}
    Progress:
      type: object
      description: |
        A run's or a sweep's progress; a calibration or a loop shows its DEM runs instead
        (`runs_done` of `runs_total`, an estimate for a loop; `message`; `step` is the runs
        done; `time_s`, the forces and `ke_j` are null).
      properties:
        stage: {type: string, enum: [settle, run, calibration, adequacy, baseline, signatures, fit, rerun, study]}
        step: {type: integer}
        runs_done: {type: integer}
        runs_total: {type: integer}
        message: {type: string, nullable: true}
        time_s: {type: number, nullable: true}
        percent: {type: number, nullable: true}
        eta_s: {type: number, nullable: true}
        draft_n: {type: number, nullable: true}
        vertical_n: {type: number, nullable: true}
        bonds_broken: {type: integer}
        ke_j: {type: number, nullable: true}
    Job:
      type: object
      required: [id, owner, kind, state, created, requeued, location]
      properties:
        id: {type: string, format: uuid}
        owner: {type: string}
        kind: {$ref: "#/components/schemas/JobKind"}
        state: {$ref: "#/components/schemas/JobState"}
        position: {type: integer, nullable: true, description: 1-based place in the queue (queued jobs)}
        progress:
          allOf: [{$ref: "#/components/schemas/Progress"}]
          nullable: true
          description: Live progress (running jobs)
        created: {type: string, format: date-time}
        started: {type: string, format: date-time, nullable: true}
        finished: {type: string, format: date-time, nullable: true}
        run_time_s: {type: number}
        summary:
          type: object
          nullable: true
          description: |
            result.json's summary (done, and unstable runs). A calibration: `best` (kn_n_m,
            kn_bar_pa_m, mean_kpa, rel_err, share_in_range), `identifiability`, `runs`; a loop:
            `verdict`, `reason`, `effect`, `runs`; both: `dem_runs` (distinct DEM runs),
            `dem_runs_kept` (in `memo/`), `dem_runs_executed` (executions over all dispatches:
            more than `dem_runs` only if a run was run twice) and
            `dem_runs_executed_last_dispatch`.
        reason: {type: string, nullable: true, description: Why it failed or was cancelled}
        requeued: {type: integer, description: Times it was queued again because the server stopped while it ran}
        note: {type: string, nullable: true}
        seed: {type: integer, nullable: true}
        disk_bytes: {type: integer}
        location: {type: string}
