openapi: 3.0.3
info:
  title: Clipwise API
  version: 0.1.0
  description: Human preference collection for robot learning.
paths:
  /api/v1/clips/{clip_id}:
    get:
      operationId: clips_retrieve
      description: 'One clip: status, error, media links (PM or ML engineer; read
        scope).'
      parameters:
      - in: path
        name: clip_id
        schema:
          type: integer
        required: true
      tags:
      - segments
      security:
      - tokenAuth: []
      - cookieAuth: []
      responses:
        '200':
          content:
            application/json:
              schema:
                $ref: '#/components/schemas/Clip'
          description: ''
        '401':
          content:
            application/json:
              schema:
                $ref: '#/components/schemas/ApiError'
          description: No credentials, or an unknown, revoked or expired token.
        '403':
          content:
            application/json:
              schema:
                $ref: '#/components/schemas/ApiError'
          description: Authenticated, but this role or token scope may not do this.
        '404':
          content:
            application/json:
              schema:
                $ref: '#/components/schemas/ApiError'
          description: No such object.
        '429':
          content:
            application/json:
              schema:
                $ref: '#/components/schemas/ApiError'
          description: Too many requests for this token; retry after the Retry-After
            header's seconds.
  /api/v1/clips/{clip_id}/{file}:
    get:
      operationId: clips_file_retrieve
      description: 'Download one file of a ready clip: video (MP4), poster (JPEG)
        or frames (.npy) (PM or ML engineer; read scope).'
      parameters:
      - in: path
        name: clip_id
        schema:
          type: integer
        required: true
      - in: path
        name: file
        schema:
          type: string
        required: true
      tags:
      - segments
      security:
      - tokenAuth: []
      - cookieAuth: []
      responses:
        '200':
          content:
            application/octet-stream:
              schema:
                type: string
                format: binary
          description: The file.
        '302':
          description: 'On object storage: a redirect to a presigned URL of the file,
            valid for a short time (CLIPWISE_MEDIA_URL_EXPIRY_S). Follow it without
            the Authorization header; X-Checksum-SHA256, where the endpoint sends
            one, is on this answer.'
        '401':
          content:
            application/json:
              schema:
                $ref: '#/components/schemas/ApiError'
          description: No credentials, or an unknown, revoked or expired token.
        '403':
          content:
            application/json:
              schema:
                $ref: '#/components/schemas/ApiError'
          description: Authenticated, but this role or token scope may not do this.
        '404':
          content:
            application/json:
              schema:
                $ref: '#/components/schemas/ApiError'
          description: No such object.
        '429':
          content:
            application/json:
              schema:
                $ref: '#/components/schemas/ApiError'
          description: Too many requests for this token; retry after the Retry-After
            header's seconds.
  /api/v1/exports/{export_id}:
    get:
      operationId: exports_retrieve
      description: 'One export: build status and progress, then counts and checksum
        (PM or ML engineer; read scope).'
      parameters:
      - in: path
        name: export_id
        schema:
          type: integer
        required: true
      tags:
      - datasets
      security:
      - tokenAuth: []
      - cookieAuth: []
      responses:
        '200':
          content:
            application/json:
              schema:
                $ref: '#/components/schemas/Export'
          description: ''
        '401':
          content:
            application/json:
              schema:
                $ref: '#/components/schemas/ApiError'
          description: No credentials, or an unknown, revoked or expired token.
        '403':
          content:
            application/json:
              schema:
                $ref: '#/components/schemas/ApiError'
          description: Authenticated, but this role or token scope may not do this.
        '404':
          content:
            application/json:
              schema:
                $ref: '#/components/schemas/ApiError'
          description: No such object.
        '429':
          content:
            application/json:
              schema:
                $ref: '#/components/schemas/ApiError'
          description: Too many requests for this token; retry after the Retry-After
            header's seconds.
  /api/v1/exports/{export_id}/download:
    get:
      operationId: exports_download_retrieve
      description: Stream a ready export's zip; X-Checksum-SHA256 carries its checksum
        (PM or ML engineer; read scope).
      parameters:
      - in: path
        name: export_id
        schema:
          type: integer
        required: true
      tags:
      - datasets
      security:
      - tokenAuth: []
      - cookieAuth: []
      responses:
        '200':
          content:
            application/zip:
              schema:
                type: string
                format: binary
          description: The dataset zip (see docs/API.md).
        '302':
          description: 'On object storage: a redirect to a presigned URL of the file,
            valid for a short time (CLIPWISE_MEDIA_URL_EXPIRY_S). Follow it without
            the Authorization header; X-Checksum-SHA256, where the endpoint sends
            one, is on this answer.'
        '401':
          content:
            application/json:
              schema:
                $ref: '#/components/schemas/ApiError'
          description: No credentials, or an unknown, revoked or expired token.
        '403':
          content:
            application/json:
              schema:
                $ref: '#/components/schemas/ApiError'
          description: Authenticated, but this role or token scope may not do this.
        '404':
          content:
            application/json:
              schema:
                $ref: '#/components/schemas/ApiError'
          description: No such object.
        '429':
          content:
            application/json:
              schema:
                $ref: '#/components/schemas/ApiError'
          description: Too many requests for this token; retry after the Retry-After
            header's seconds.
        '409':
          content:
            application/json:
              schema:
                $ref: '#/components/schemas/ApiError'
          description: The export is pending, running or failed.
  /api/v1/judgements:
    post:
      operationId: judgements_create
      description: Answer a leased pair in screen terms; a client_id repeated on the
        same lease is a no-op.
      tags:
      - annotation
      requestBody:
        content:
          application/json:
            schema:
              $ref: '#/components/schemas/JudgementSubmitInputRequest'
        required: true
      security:
      - cookieAuth: []
      responses:
        '201':
          content:
            application/json:
              schema:
                $ref: '#/components/schemas/JudgementSubmitOutput'
          description: ''
        '200':
          content:
            application/json:
              schema:
                $ref: '#/components/schemas/JudgementSubmitOutput'
          description: 'The same client_id was submitted before for this lease: nothing
            changed.'
        '400':
          content:
            application/json:
              schema:
                $ref: '#/components/schemas/ApiError'
          description: Bad choice or ids.
        '403':
          content:
            application/json:
              schema:
                $ref: '#/components/schemas/ApiError'
          description: Not your lease, or you may not work on this project.
        '409':
          content:
            application/json:
              schema:
                $ref: '#/components/schemas/ApiError'
          description: already_answered; lease_expired (the pair has all its votes,
            or its remaining votes are held by other annotators); client_id_reused
            (the client_id was used for another lease); answered_too_early (the project
            requires watching and the clips have not played through once).
  /api/v1/leases/release:
    post:
      operationId: leases_release_create
      description: 'Give back leases not answered, e.g. when the annotator leaves
        the page: their slots are free at once.'
      tags:
      - annotation
      requestBody:
        content:
          application/json:
            schema:
              $ref: '#/components/schemas/LeaseReleaseInputRequest'
        required: true
      security:
      - cookieAuth: []
      responses:
        '200':
          content:
            application/json:
              schema:
                $ref: '#/components/schemas/LeaseReleaseOutput'
          description: ''
        '400':
          content:
            application/json:
              schema:
                $ref: '#/components/schemas/ApiError'
          description: Not a list of lease ids.
  /api/v1/projects:
    get:
      operationId: projects_list
      description: List projects (PM or ML engineer; read scope).
      parameters:
      - name: limit
        required: false
        in: query
        description: Number of results to return per page.
        schema:
          type: integer
      - name: offset
        required: false
        in: query
        description: The initial index from which to return the results.
        schema:
          type: integer
      tags:
      - projects
      security:
      - tokenAuth: []
      - cookieAuth: []
      responses:
        '200':
          content:
            application/json:
              schema:
                $ref: '#/components/schemas/PaginatedProjectList'
          description: ''
        '401':
          content:
            application/json:
              schema:
                $ref: '#/components/schemas/ApiError'
          description: No credentials, or an unknown, revoked or expired token.
        '403':
          content:
            application/json:
              schema:
                $ref: '#/components/schemas/ApiError'
          description: Authenticated, but this role or token scope may not do this.
        '429':
          content:
            application/json:
              schema:
                $ref: '#/components/schemas/ApiError'
          description: Too many requests for this token; retry after the Retry-After
            header's seconds.
  /api/v1/projects/{project_id}:
    get:
      operationId: projects_retrieve
      description: One project with its environment's array sizes (PM or ML engineer;
        read scope).
      parameters:
      - in: path
        name: project_id
        schema:
          type: integer
        required: true
      tags:
      - projects
      security:
      - tokenAuth: []
      - cookieAuth: []
      responses:
        '200':
          content:
            application/json:
              schema:
                $ref: '#/components/schemas/Project'
          description: ''
        '401':
          content:
            application/json:
              schema:
                $ref: '#/components/schemas/ApiError'
          description: No credentials, or an unknown, revoked or expired token.
        '403':
          content:
            application/json:
              schema:
                $ref: '#/components/schemas/ApiError'
          description: Authenticated, but this role or token scope may not do this.
        '404':
          content:
            application/json:
              schema:
                $ref: '#/components/schemas/ApiError'
          description: No such object.
        '429':
          content:
            application/json:
              schema:
                $ref: '#/components/schemas/ApiError'
          description: Too many requests for this token; retry after the Retry-After
            header's seconds.
  /api/v1/projects/{project_id}/exports:
    get:
      operationId: projects_exports_list
      description: A project's dataset exports, newest first (PM or ML engineer; read
        scope).
      parameters:
      - name: limit
        required: false
        in: query
        description: Number of results to return per page.
        schema:
          type: integer
      - name: offset
        required: false
        in: query
        description: The initial index from which to return the results.
        schema:
          type: integer
      - in: path
        name: project_id
        schema:
          type: integer
        required: true
      tags:
      - datasets
      security:
      - tokenAuth: []
      - cookieAuth: []
      responses:
        '200':
          content:
            application/json:
              schema:
                $ref: '#/components/schemas/PaginatedExportList'
          description: ''
        '401':
          content:
            application/json:
              schema:
                $ref: '#/components/schemas/ApiError'
          description: No credentials, or an unknown, revoked or expired token.
        '403':
          content:
            application/json:
              schema:
                $ref: '#/components/schemas/ApiError'
          description: Authenticated, but this role or token scope may not do this.
        '404':
          content:
            application/json:
              schema:
                $ref: '#/components/schemas/ApiError'
          description: No such object.
        '429':
          content:
            application/json:
              schema:
                $ref: '#/components/schemas/ApiError'
          description: Too many requests for this token; retry after the Retry-After
            header's seconds.
  /api/v1/projects/{project_id}/exports/start:
    post:
      operationId: projects_exports_start_create
      description: Start building a new dataset version from the preferences as of
        now (PM or ML engineer; read scope).
      parameters:
      - in: path
        name: project_id
        schema:
          type: integer
        required: true
      tags:
      - datasets
      requestBody:
        content:
          application/json:
            schema:
              $ref: '#/components/schemas/ExportStartInputRequest'
      security:
      - tokenAuth: []
      - cookieAuth: []
      responses:
        '202':
          content:
            application/json:
              schema:
                $ref: '#/components/schemas/Export'
          description: ''
        '400':
          content:
            application/json:
              schema:
                $ref: '#/components/schemas/ApiError'
          description: Invalid input; `field` names the input at fault.
        '401':
          content:
            application/json:
              schema:
                $ref: '#/components/schemas/ApiError'
          description: No credentials, or an unknown, revoked or expired token.
        '403':
          content:
            application/json:
              schema:
                $ref: '#/components/schemas/ApiError'
          description: Authenticated, but this role or token scope may not do this.
        '404':
          content:
            application/json:
              schema:
                $ref: '#/components/schemas/ApiError'
          description: No such object.
        '429':
          content:
            application/json:
              schema:
                $ref: '#/components/schemas/ApiError'
          description: Too many requests for this token; retry after the Retry-After
            header's seconds.
  /api/v1/projects/{project_id}/judgements:
    get:
      operationId: projects_judgements_list
      description: A project's individual votes, annotators pseudonymised per project
        (PM or ML engineer; read scope).
      parameters:
      - in: query
        name: created_after
        schema:
          type: string
          format: date-time
        description: Only votes cast after this instant.
      - name: limit
        required: false
        in: query
        description: Number of results to return per page.
        schema:
          type: integer
      - name: offset
        required: false
        in: query
        description: The initial index from which to return the results.
        schema:
          type: integer
      - in: query
        name: pair
        schema:
          type: integer
          minimum: 1
      - in: path
        name: project_id
        schema:
          type: integer
        required: true
      tags:
      - labels
      security:
      - tokenAuth: []
      - cookieAuth: []
      responses:
        '200':
          content:
            application/json:
              schema:
                $ref: '#/components/schemas/PaginatedJudgementListOutputList'
          description: ''
        '400':
          content:
            application/json:
              schema:
                $ref: '#/components/schemas/ApiError'
          description: Invalid input; `field` names the input at fault.
        '401':
          content:
            application/json:
              schema:
                $ref: '#/components/schemas/ApiError'
          description: No credentials, or an unknown, revoked or expired token.
        '403':
          content:
            application/json:
              schema:
                $ref: '#/components/schemas/ApiError'
          description: Authenticated, but this role or token scope may not do this.
        '404':
          content:
            application/json:
              schema:
                $ref: '#/components/schemas/ApiError'
          description: No such object.
        '429':
          content:
            application/json:
              schema:
                $ref: '#/components/schemas/ApiError'
          description: Too many requests for this token; retry after the Retry-After
            header's seconds.
  /api/v1/projects/{project_id}/next-pair:
    post:
      operationId: projects_next_pair_create
      description: Lease the next pair to compare (an annotator admitted to the project
        and qualified).
      parameters:
      - in: path
        name: project_id
        schema:
          type: integer
        required: true
      tags:
      - annotation
      security:
      - cookieAuth: []
      responses:
        '200':
          content:
            application/json:
              schema:
                $ref: '#/components/schemas/PairNextOutput'
          description: ''
        '204':
          description: No pair is waiting for this annotator right now.
        '403':
          content:
            application/json:
              schema:
                $ref: '#/components/schemas/ApiError'
          description: Not qualified, paused or removed.
        '404':
          content:
            application/json:
              schema:
                $ref: '#/components/schemas/ApiError'
          description: 'not_admitted: not on this project, or no such project (the
            two read the same).'
        '409':
          content:
            application/json:
              schema:
                $ref: '#/components/schemas/ApiError'
          description: 'too_many_leases: the annotator already holds the project''s
            max_live_leases unanswered pairs; answer or leave one first.'
  /api/v1/projects/{project_id}/pairs:
    get:
      operationId: projects_pairs_list
      description: A project's pairs, gold pairs excepted (PM or ML engineer; read
        scope).
      parameters:
      - in: query
        name: kind
        schema:
          enum:
          - production
          - overlap
          - honeypot
          type: string
          minLength: 1
        description: |-
          * `production` - Production
          * `overlap` - Overlap (agreement set)
          * `honeypot` - Honeypot
      - name: limit
        required: false
        in: query
        description: Number of results to return per page.
        schema:
          type: integer
      - name: offset
        required: false
        in: query
        description: The initial index from which to return the results.
        schema:
          type: integer
      - in: path
        name: project_id
        schema:
          type: integer
        required: true
      - in: query
        name: state
        schema:
          enum:
          - open
          - complete
          type: string
          minLength: 1
        description: |-
          * `open` - Open
          * `complete` - Complete
      tags:
      - labels
      security:
      - tokenAuth: []
      - cookieAuth: []
      responses:
        '200':
          content:
            application/json:
              schema:
                $ref: '#/components/schemas/PaginatedPairList'
          description: ''
        '400':
          content:
            application/json:
              schema:
                $ref: '#/components/schemas/ApiError'
          description: Invalid input; `field` names the input at fault.
        '401':
          content:
            application/json:
              schema:
                $ref: '#/components/schemas/ApiError'
          description: No credentials, or an unknown, revoked or expired token.
        '403':
          content:
            application/json:
              schema:
                $ref: '#/components/schemas/ApiError'
          description: Authenticated, but this role or token scope may not do this.
        '404':
          content:
            application/json:
              schema:
                $ref: '#/components/schemas/ApiError'
          description: No such object.
        '429':
          content:
            application/json:
              schema:
                $ref: '#/components/schemas/ApiError'
          description: Too many requests for this token; retry after the Retry-After
            header's seconds.
  /api/v1/projects/{project_id}/preferences:
    get:
      operationId: projects_preferences_list
      description: A project's preferences, filtered as an export would be (PM or
        ML engineer; read scope).
      parameters:
      - in: query
        name: agreement
        schema:
          enum:
          - majority
          - unanimous
          type: string
          default: majority
          minLength: 1
        description: |-
          majority: every plurality outcome; unanimous: only pairs where every vote agreed.

          * `majority` - majority
          * `unanimous` - unanimous
      - in: query
        name: created_after
        schema:
          type: string
          format: date-time
          nullable: true
        description: Preferences aggregated at or after this.
      - in: query
        name: created_before
        schema:
          type: string
          format: date-time
          nullable: true
        description: Preferences aggregated before this.
      - in: query
        name: include_equal
        schema:
          type: boolean
          default: true
        description: Keep 'about equal' outcomes (mu [0.5, 0.5]).
      - in: query
        name: include_incomparable
        schema:
          type: boolean
          default: false
        description: 'Keep can''t-tell majorities and splits (mu null): for analysis,
          never for training.'
      - name: limit
        required: false
        in: query
        description: Number of results to return per page.
        schema:
          type: integer
      - in: query
        name: min_annotator_quality
        schema:
          type: number
          format: double
          maximum: 1
          minimum: 0
          nullable: true
        description: Keep only pairs whose every voter's quality is at least this.
      - name: offset
        required: false
        in: query
        description: The initial index from which to return the results.
        schema:
          type: integer
      - in: path
        name: project_id
        schema:
          type: integer
        required: true
      - in: query
        name: quality_metric
        schema:
          enum:
          - agreement
          - loo_agreement
          - honeypot
          type: string
          default: agreement
          minLength: 1
        description: |-
          agreement: share of the annotator's votes matching the pair's outcome (as of the snapshot); loo_agreement: the dashboard's agreement with the other voters' majority; honeypot: honeypot accuracy.

          * `agreement` - agreement
          * `loo_agreement` - loo_agreement
          * `honeypot` - honeypot
      - in: query
        name: voters
        schema:
          enum:
          - all
          - human
          - synthetic
          type: string
          default: all
          minLength: 1
        description: |-
          all: every pair; human: only pairs no synthetic annotator voted on; synthetic: only pairs labelled by synthetic annotators alone.

          * `all` - all
          * `human` - human
          * `synthetic` - synthetic
      tags:
      - labels
      security:
      - tokenAuth: []
      - cookieAuth: []
      responses:
        '200':
          content:
            application/json:
              schema:
                $ref: '#/components/schemas/PaginatedPreferenceList'
          description: ''
        '400':
          content:
            application/json:
              schema:
                $ref: '#/components/schemas/ApiError'
          description: Invalid input; `field` names the input at fault.
        '401':
          content:
            application/json:
              schema:
                $ref: '#/components/schemas/ApiError'
          description: No credentials, or an unknown, revoked or expired token.
        '403':
          content:
            application/json:
              schema:
                $ref: '#/components/schemas/ApiError'
          description: Authenticated, but this role or token scope may not do this.
        '404':
          content:
            application/json:
              schema:
                $ref: '#/components/schemas/ApiError'
          description: No such object.
        '429':
          content:
            application/json:
              schema:
                $ref: '#/components/schemas/ApiError'
          description: Too many requests for this token; retry after the Retry-After
            header's seconds.
  /api/v1/projects/{project_id}/queries/next:
    get:
      operationId: projects_queries_next_list
      description: The next batch of queries annotators will be served, highest active-selection
        priority first (read scope).
      parameters:
      - name: limit
        required: false
        in: query
        description: Number of results to return per page.
        schema:
          type: integer
      - name: offset
        required: false
        in: query
        description: The initial index from which to return the results.
        schema:
          type: integer
      - in: path
        name: project_id
        schema:
          type: integer
        required: true
      tags:
      - labels
      security:
      - tokenAuth: []
      - cookieAuth: []
      responses:
        '200':
          content:
            application/json:
              schema:
                $ref: '#/components/schemas/PaginatedPairList'
          description: ''
        '401':
          content:
            application/json:
              schema:
                $ref: '#/components/schemas/ApiError'
          description: No credentials, or an unknown, revoked or expired token.
        '403':
          content:
            application/json:
              schema:
                $ref: '#/components/schemas/ApiError'
          description: Authenticated, but this role or token scope may not do this.
        '404':
          content:
            application/json:
              schema:
                $ref: '#/components/schemas/ApiError'
          description: No such object.
        '429':
          content:
            application/json:
              schema:
                $ref: '#/components/schemas/ApiError'
          description: Too many requests for this token; retry after the Retry-After
            header's seconds.
  /api/v1/projects/{project_id}/quotas:
    get:
      operationId: projects_quotas_retrieve
      description: 'A project''s quotas: read them (PM or ML engineer; read scope),
        change them (PM; write scope).'
      parameters:
      - in: path
        name: project_id
        schema:
          type: integer
        required: true
      tags:
      - projects
      security:
      - tokenAuth: []
      - cookieAuth: []
      responses:
        '200':
          content:
            application/json:
              schema:
                $ref: '#/components/schemas/ProjectQuotas'
          description: ''
        '401':
          content:
            application/json:
              schema:
                $ref: '#/components/schemas/ApiError'
          description: No credentials, or an unknown, revoked or expired token.
        '403':
          content:
            application/json:
              schema:
                $ref: '#/components/schemas/ApiError'
          description: Authenticated, but this role or token scope may not do this.
        '404':
          content:
            application/json:
              schema:
                $ref: '#/components/schemas/ApiError'
          description: No such object.
        '429':
          content:
            application/json:
              schema:
                $ref: '#/components/schemas/ApiError'
          description: Too many requests for this token; retry after the Retry-After
            header's seconds.
    patch:
      operationId: projects_quotas_partial_update
      description: 'A project''s quotas: read them (PM or ML engineer; read scope),
        change them (PM; write scope).'
      parameters:
      - in: path
        name: project_id
        schema:
          type: integer
        required: true
      tags:
      - projects
      requestBody:
        content:
          application/json:
            schema:
              $ref: '#/components/schemas/PatchedProjectQuotasInputRequest'
      security:
      - tokenAuth: []
      - cookieAuth: []
      responses:
        '200':
          content:
            application/json:
              schema:
                $ref: '#/components/schemas/ProjectQuotas'
          description: ''
        '400':
          content:
            application/json:
              schema:
                $ref: '#/components/schemas/ApiError'
          description: Invalid input; `field` names the input at fault.
        '401':
          content:
            application/json:
              schema:
                $ref: '#/components/schemas/ApiError'
          description: No credentials, or an unknown, revoked or expired token.
        '403':
          content:
            application/json:
              schema:
                $ref: '#/components/schemas/ApiError'
          description: Authenticated, but this role or token scope may not do this.
        '404':
          content:
            application/json:
              schema:
                $ref: '#/components/schemas/ApiError'
          description: No such object.
        '429':
          content:
            application/json:
              schema:
                $ref: '#/components/schemas/ApiError'
          description: Too many requests for this token; retry after the Retry-After
            header's seconds.
  /api/v1/projects/{project_id}/runs:
    get:
      operationId: projects_runs_list
      description: A project's training runs, newest first (PM or ML engineer; read
        scope).
      parameters:
      - name: limit
        required: false
        in: query
        description: Number of results to return per page.
        schema:
          type: integer
      - name: offset
        required: false
        in: query
        description: The initial index from which to return the results.
        schema:
          type: integer
      - in: path
        name: project_id
        schema:
          type: integer
        required: true
      tags:
      - runs
      security:
      - tokenAuth: []
      - cookieAuth: []
      responses:
        '200':
          content:
            application/json:
              schema:
                $ref: '#/components/schemas/PaginatedRunList'
          description: ''
        '401':
          content:
            application/json:
              schema:
                $ref: '#/components/schemas/ApiError'
          description: No credentials, or an unknown, revoked or expired token.
        '403':
          content:
            application/json:
              schema:
                $ref: '#/components/schemas/ApiError'
          description: Authenticated, but this role or token scope may not do this.
        '404':
          content:
            application/json:
              schema:
                $ref: '#/components/schemas/ApiError'
          description: No such object.
        '429':
          content:
            application/json:
              schema:
                $ref: '#/components/schemas/ApiError'
          description: Too many requests for this token; retry after the Retry-After
            header's seconds.
  /api/v1/projects/{project_id}/runs/start:
    post:
      operationId: projects_runs_start_create
      description: Queue reward-model training on the project's preferences (PM or
        ML engineer; write scope); one run at a time.
      parameters:
      - in: path
        name: project_id
        schema:
          type: integer
        required: true
      tags:
      - runs
      requestBody:
        content:
          application/json:
            schema:
              $ref: '#/components/schemas/RunStartInputRequest'
      security:
      - tokenAuth: []
      - cookieAuth: []
      responses:
        '202':
          content:
            application/json:
              schema:
                $ref: '#/components/schemas/Run'
          description: ''
        '400':
          content:
            application/json:
              schema:
                $ref: '#/components/schemas/ApiError'
          description: Bad settings, or too few preferences.
        '401':
          content:
            application/json:
              schema:
                $ref: '#/components/schemas/ApiError'
          description: No credentials, or an unknown, revoked or expired token.
        '403':
          content:
            application/json:
              schema:
                $ref: '#/components/schemas/ApiError'
          description: Authenticated, but this role or token scope may not do this.
        '404':
          content:
            application/json:
              schema:
                $ref: '#/components/schemas/ApiError'
          description: No such object.
        '429':
          content:
            application/json:
              schema:
                $ref: '#/components/schemas/ApiError'
          description: Too many requests for this token; retry after the Retry-After
            header's seconds.
        '409':
          content:
            application/json:
              schema:
                $ref: '#/components/schemas/ApiError'
          description: Another run of this project is active.
  /api/v1/projects/{project_id}/segments:
    get:
      operationId: projects_segments_list
      description: A project's segments with clip status and media links (PM or ML
        engineer; read scope).
      parameters:
      - in: query
        name: clip_status
        schema:
          enum:
          - pending
          - rendering
          - ready
          - failed
          type: string
          minLength: 1
        description: |-
          * `pending` - Pending
          * `rendering` - Rendering
          * `ready` - Ready
          * `failed` - Failed
      - name: limit
        required: false
        in: query
        description: Number of results to return per page.
        schema:
          type: integer
      - name: offset
        required: false
        in: query
        description: The initial index from which to return the results.
        schema:
          type: integer
      - in: path
        name: project_id
        schema:
          type: integer
        required: true
      - in: query
        name: trajectory
        schema:
          type: integer
          minimum: 1
      tags:
      - segments
      security:
      - tokenAuth: []
      - cookieAuth: []
      responses:
        '200':
          content:
            application/json:
              schema:
                $ref: '#/components/schemas/PaginatedSegmentList'
          description: ''
        '400':
          content:
            application/json:
              schema:
                $ref: '#/components/schemas/ApiError'
          description: Invalid input; `field` names the input at fault.
        '401':
          content:
            application/json:
              schema:
                $ref: '#/components/schemas/ApiError'
          description: No credentials, or an unknown, revoked or expired token.
        '403':
          content:
            application/json:
              schema:
                $ref: '#/components/schemas/ApiError'
          description: Authenticated, but this role or token scope may not do this.
        '404':
          content:
            application/json:
              schema:
                $ref: '#/components/schemas/ApiError'
          description: No such object.
        '429':
          content:
            application/json:
              schema:
                $ref: '#/components/schemas/ApiError'
          description: Too many requests for this token; retry after the Retry-After
            header's seconds.
  /api/v1/projects/{project_id}/trajectories:
    post:
      operationId: projects_trajectories_create
      description: Upload a trajectory .npz from an RL run (PM or ML engineer; write
        scope); it is cut and rendered.
      parameters:
      - in: path
        name: project_id
        schema:
          type: integer
        required: true
      tags:
      - trajectories
      requestBody:
        content:
          multipart/form-data:
            schema:
              $ref: '#/components/schemas/TrajectoryUploadInputRequest'
        required: true
      security:
      - tokenAuth: []
      - cookieAuth: []
      responses:
        '201':
          content:
            application/json:
              schema:
                $ref: '#/components/schemas/TrajectoryUploaded'
          description: ''
        '400':
          content:
            application/json:
              schema:
                $ref: '#/components/schemas/ApiError'
          description: 'The file was refused (field names the array or ''file''),
            a duplicate, or its states look implausible (code implausible_states:
            send accept_warnings=true to store it anyway).'
        '401':
          content:
            application/json:
              schema:
                $ref: '#/components/schemas/ApiError'
          description: No credentials, or an unknown, revoked or expired token.
        '403':
          content:
            application/json:
              schema:
                $ref: '#/components/schemas/ApiError'
          description: Authenticated, but this role or token scope may not do this.
        '404':
          content:
            application/json:
              schema:
                $ref: '#/components/schemas/ApiError'
          description: No such object.
        '413':
          content:
            application/json:
              schema:
                $ref: '#/components/schemas/ApiError'
          description: The file is larger than the project's max_upload_mib, or would
            make more segments than its max_segments_per_upload (code quota_exceeded;
            `quota` names the limit). Nothing was stored.
        '422':
          content:
            application/json:
              schema:
                $ref: '#/components/schemas/ApiError'
          description: The project would hold more segments than its max_segments
            (code quota_exceeded). Nothing was stored.
        '429':
          content:
            application/json:
              schema:
                $ref: '#/components/schemas/ApiError'
          description: 'Too many requests for this token (code throttled), or the
            project''s clips waiting for rendering would go over its max_render_frames_queued
            (code quota_exceeded): retry after the Retry-After header''s seconds.
            Nothing was stored.'
  /api/v1/qualification/attempts/{attempt_id}/next:
    post:
      operationId: qualification_attempts_next_create
      description: The attempt's item to show now (served one at a time, each after
        the previous answer), or done.
      parameters:
      - in: path
        name: attempt_id
        schema:
          type: integer
        required: true
      tags:
      - qualification
      security:
      - cookieAuth: []
      responses:
        '200':
          content:
            application/json:
              schema:
                $ref: '#/components/schemas/ItemNextOutput'
          description: ''
        '403':
          content:
            application/json:
              schema:
                $ref: '#/components/schemas/ApiError'
          description: This attempt is not yours.
        '404':
          content:
            application/json:
              schema:
                $ref: '#/components/schemas/ApiError'
          description: No such object.
        '409':
          content:
            application/json:
              schema:
                $ref: '#/components/schemas/ApiError'
          description: The attempt is submitted; see the result.
  /api/v1/qualification/items/{token}/answer:
    post:
      operationId: qualification_items_answer_create
      description: Record the answer to the item on screen, in screen terms; answers
        are final, scoring happens on submit.
      parameters:
      - in: path
        name: token
        schema:
          type: string
          format: uuid
        required: true
      tags:
      - qualification
      requestBody:
        content:
          application/json:
            schema:
              $ref: '#/components/schemas/ItemAnswerInputRequest'
          application/x-www-form-urlencoded:
            schema:
              $ref: '#/components/schemas/ItemAnswerInputRequest'
          multipart/form-data:
            schema:
              $ref: '#/components/schemas/ItemAnswerInputRequest'
        required: true
      security:
      - cookieAuth: []
      responses:
        '200':
          content:
            application/json:
              schema:
                $ref: '#/components/schemas/ItemAnswerOutput'
          description: ''
        '400':
          content:
            application/json:
              schema:
                $ref: '#/components/schemas/ApiError'
          description: Invalid input; `field` names the input at fault.
        '403':
          content:
            application/json:
              schema:
                $ref: '#/components/schemas/ApiError'
          description: This test item is not yours.
        '409':
          content:
            application/json:
              schema:
                $ref: '#/components/schemas/ApiError'
          description: The item is not shown yet or answered already, or the attempt
            is submitted.
  /api/v1/runs/{run_id}:
    get:
      operationId: runs_retrieve
      description: A run's status, progress and per-epoch metrics (PM or ML engineer;
        read scope).
      parameters:
      - in: path
        name: run_id
        schema:
          type: integer
        required: true
      tags:
      - runs
      security:
      - tokenAuth: []
      - cookieAuth: []
      responses:
        '200':
          content:
            application/json:
              schema:
                $ref: '#/components/schemas/Run'
          description: ''
        '401':
          content:
            application/json:
              schema:
                $ref: '#/components/schemas/ApiError'
          description: No credentials, or an unknown, revoked or expired token.
        '403':
          content:
            application/json:
              schema:
                $ref: '#/components/schemas/ApiError'
          description: Authenticated, but this role or token scope may not do this.
        '404':
          content:
            application/json:
              schema:
                $ref: '#/components/schemas/ApiError'
          description: No such object.
        '429':
          content:
            application/json:
              schema:
                $ref: '#/components/schemas/ApiError'
          description: Too many requests for this token; retry after the Retry-After
            header's seconds.
  /api/v1/runs/{run_id}/bundle:
    get:
      operationId: runs_bundle_retrieve
      description: 'Stream a succeeded run''s bundle as a zip: model.safetensors,
        config.json, reward.onnx, README.md (read scope).'
      parameters:
      - in: path
        name: run_id
        schema:
          type: integer
        required: true
      tags:
      - runs
      security:
      - tokenAuth: []
      - cookieAuth: []
      responses:
        '200':
          content:
            application/zip:
              schema:
                type: string
                format: binary
          description: The bundle zip; load it with load_bundle().
        '302':
          description: 'On object storage: a redirect to a presigned URL of the file,
            valid for a short time (CLIPWISE_MEDIA_URL_EXPIRY_S). Follow it without
            the Authorization header; X-Checksum-SHA256, where the endpoint sends
            one, is on this answer.'
        '401':
          content:
            application/json:
              schema:
                $ref: '#/components/schemas/ApiError'
          description: No credentials, or an unknown, revoked or expired token.
        '403':
          content:
            application/json:
              schema:
                $ref: '#/components/schemas/ApiError'
          description: Authenticated, but this role or token scope may not do this.
        '404':
          content:
            application/json:
              schema:
                $ref: '#/components/schemas/ApiError'
          description: No such object.
        '429':
          content:
            application/json:
              schema:
                $ref: '#/components/schemas/ApiError'
          description: Too many requests for this token; retry after the Retry-After
            header's seconds.
        '409':
          content:
            application/json:
              schema:
                $ref: '#/components/schemas/ApiError'
          description: The run has not succeeded (no bundle).
  /api/v1/runs/{run_id}/cancel:
    post:
      operationId: runs_cancel_create
      description: 'Cancel a run: a queued one at once, a running one after its current
        epoch (PM or ML engineer; write scope).'
      parameters:
      - in: path
        name: run_id
        schema:
          type: integer
        required: true
      tags:
      - runs
      security:
      - tokenAuth: []
      - cookieAuth: []
      responses:
        '200':
          content:
            application/json:
              schema:
                $ref: '#/components/schemas/Run'
          description: ''
        '401':
          content:
            application/json:
              schema:
                $ref: '#/components/schemas/ApiError'
          description: No credentials, or an unknown, revoked or expired token.
        '403':
          content:
            application/json:
              schema:
                $ref: '#/components/schemas/ApiError'
          description: Authenticated, but this role or token scope may not do this.
        '404':
          content:
            application/json:
              schema:
                $ref: '#/components/schemas/ApiError'
          description: No such object.
        '429':
          content:
            application/json:
              schema:
                $ref: '#/components/schemas/ApiError'
          description: Too many requests for this token; retry after the Retry-After
            header's seconds.
        '409':
          content:
            application/json:
              schema:
                $ref: '#/components/schemas/ApiError'
          description: The run has finished already.
  /api/v1/segments/{segment_id}:
    get:
      operationId: segments_retrieve
      description: One segment with its clip (PM or ML engineer; read scope).
      parameters:
      - in: path
        name: segment_id
        schema:
          type: integer
        required: true
      tags:
      - segments
      security:
      - tokenAuth: []
      - cookieAuth: []
      responses:
        '200':
          content:
            application/json:
              schema:
                $ref: '#/components/schemas/Segment'
          description: ''
        '401':
          content:
            application/json:
              schema:
                $ref: '#/components/schemas/ApiError'
          description: No credentials, or an unknown, revoked or expired token.
        '403':
          content:
            application/json:
              schema:
                $ref: '#/components/schemas/ApiError'
          description: Authenticated, but this role or token scope may not do this.
        '404':
          content:
            application/json:
              schema:
                $ref: '#/components/schemas/ApiError'
          description: No such object.
        '429':
          content:
            application/json:
              schema:
                $ref: '#/components/schemas/ApiError'
          description: Too many requests for this token; retry after the Retry-After
            header's seconds.
  /api/v1/trajectories/{trajectory_id}:
    get:
      operationId: trajectories_retrieve
      description: A trajectory's segments and its clips' render status (PM or ML
        engineer; read scope).
      parameters:
      - in: path
        name: trajectory_id
        schema:
          type: integer
        required: true
      tags:
      - trajectories
      security:
      - tokenAuth: []
      - cookieAuth: []
      responses:
        '200':
          content:
            application/json:
              schema:
                $ref: '#/components/schemas/Trajectory'
          description: ''
        '401':
          content:
            application/json:
              schema:
                $ref: '#/components/schemas/ApiError'
          description: No credentials, or an unknown, revoked or expired token.
        '403':
          content:
            application/json:
              schema:
                $ref: '#/components/schemas/ApiError'
          description: Authenticated, but this role or token scope may not do this.
        '404':
          content:
            application/json:
              schema:
                $ref: '#/components/schemas/ApiError'
          description: No such object.
        '429':
          content:
            application/json:
              schema:
                $ref: '#/components/schemas/ApiError'
          description: Too many requests for this token; retry after the Retry-After
            header's seconds.
components:
  schemas:
    AgreementEnum:
      enum:
      - majority
      - unanimous
      type: string
      description: |-
        * `majority` - majority
        * `unanimous` - unanimous
    ApiError:
      type: object
      description: The error body of every ML API refusal.
      properties:
        detail:
          type: string
          description: What is wrong and what to do, for a person.
        code:
          type: string
          description: A stable machine-readable code, e.g. not_found, throttled,
            invalid_trajectory.
        field:
          type: string
          description: The input field at fault, when there is one.
        quota:
          allOf:
          - $ref: '#/components/schemas/ApiQuota'
          description: The limit that was reached (code quota_exceeded only).
      required:
      - code
      - detail
    ApiQuota:
      type: object
      description: Which quota a refused request would have gone over, and by how
        much.
      properties:
        name:
          type: string
          description: The project setting, e.g. max_segments_per_upload.
        limit:
          type: integer
          description: 'Its value: the most the project allows.'
        requested:
          type: integer
          description: What this request asked for.
        in_use:
          type: integer
          nullable: true
          description: What the project holds already (null for a per-upload limit).
        unit:
          type: string
          description: 'What the numbers count: bytes, segments or frames.'
      required:
      - in_use
      - limit
      - name
      - requested
      - unit
    ArchitectureEnum:
      enum:
      - mlp
      - resnet18
      type: string
      description: |-
        * `mlp` - MLP 256-256-1 on observation and action
        * `resnet18` - ResNet-18 encoder + MLP head on frames
    Clip:
      type: object
      description: A segment's rendered media (absolute URLs of the checked download
        endpoint once ready).
      properties:
        id:
          type: integer
        segment:
          type: integer
        status:
          $ref: '#/components/schemas/ClipStatusEnum'
        video:
          type: string
          format: uri
          nullable: true
          description: H.264 MP4.
        poster:
          type: string
          format: uri
          nullable: true
          description: First-frame image.
        frames:
          type: string
          format: uri
          nullable: true
          description: .npy uint8 (N, 96, 96, 3) frames for vision models.
        fps:
          type: integer
          nullable: true
        n_frames:
          type: integer
          nullable: true
        duration_s:
          type: number
          format: double
          nullable: true
        error:
          type: string
      required:
      - duration_s
      - error
      - fps
      - frames
      - id
      - n_frames
      - poster
      - segment
      - status
      - video
    ClipCounts:
      type: object
      description: Clips by status.
      properties:
        pending:
          type: integer
        rendering:
          type: integer
        ready:
          type: integer
        failed:
          type: integer
        total:
          type: integer
      required:
      - failed
      - pending
      - ready
      - rendering
      - total
    ClipMedia:
      type: object
      description: 'Media URLs of one side of a pair: opaque, for this lease and this
        annotator only, until the lease ends.'
      properties:
        video:
          type: string
        poster:
          type: string
      required:
      - poster
      - video
    ClipStatusEnum:
      enum:
      - pending
      - rendering
      - ready
      - failed
      type: string
      description: |-
        * `pending` - Pending
        * `rendering` - Rendering
        * `ready` - Ready
        * `failed` - Failed
    EncoderModeEnum:
      enum:
      - frozen
      - finetune
      type: string
      description: |-
        * `frozen` - Frozen (embeddings computed once per clip)
        * `finetune` - Fine-tuned
    EnvSpec:
      type: object
      description: Array sizes an uploaded trajectory of this project must have.
      properties:
        nq:
          type: integer
          description: Columns of qpos.
        nv:
          type: integer
          description: Columns of qvel.
        obs_dim:
          type: integer
          description: Columns of observations.
        act_dim:
          type: integer
          description: Columns of actions.
        dt:
          type: number
          format: double
          description: Simulated seconds per step.
        segment_steps:
          type: integer
          description: 'Steps per segment: the shortest trajectory accepted.'
      required:
      - act_dim
      - dt
      - nq
      - nv
      - obs_dim
      - segment_steps
    Export:
      type: object
      description: 'A dataset export: its filters, build status and, once ready, counts,
        checksum and download link.'
      properties:
        id:
          type: integer
        project:
          type: integer
        version:
          type: integer
          description: 1, 2, 3 … per project; an export never changes once ready.
        format:
          $ref: '#/components/schemas/FormatEnum'
        filters:
          type: object
          additionalProperties: {}
          description: The normalized filters it was built with.
        snapshot_at:
          type: string
          format: date-time
          description: Preferences created after this are not in it.
        status:
          $ref: '#/components/schemas/ExportStatusEnum'
        progress:
          type: number
          format: double
          description: 0 to 1.
        counts:
          type: object
          additionalProperties: {}
          description: preferences, by_outcome, judgements, annotators, segments.
        sha256:
          type: string
          description: Of the whole zip.
        size_bytes:
          type: integer
          nullable: true
        error:
          type: string
        download:
          type: string
          format: uri
          nullable: true
        created_by:
          type: string
          nullable: true
        created_at:
          type: string
          format: date-time
        finished_at:
          type: string
          format: date-time
          nullable: true
      required:
      - counts
      - created_at
      - created_by
      - download
      - error
      - filters
      - finished_at
      - format
      - id
      - progress
      - project
      - sha256
      - size_bytes
      - snapshot_at
      - status
      - version
    ExportStartInputRequest:
      type: object
      description: Which preferences a dataset holds (the same filters for the list
        and for exports).
      properties:
        agreement:
          allOf:
          - $ref: '#/components/schemas/AgreementEnum'
          default: majority
          description: |-
            majority: every plurality outcome; unanimous: only pairs where every vote agreed.

            * `majority` - majority
            * `unanimous` - unanimous
        include_equal:
          type: boolean
          default: true
          description: Keep 'about equal' outcomes (mu [0.5, 0.5]).
        include_incomparable:
          type: boolean
          default: false
          description: 'Keep can''t-tell majorities and splits (mu null): for analysis,
            never for training.'
        min_annotator_quality:
          type: number
          format: double
          maximum: 1
          minimum: 0
          nullable: true
          description: Keep only pairs whose every voter's quality is at least this.
        quality_metric:
          allOf:
          - $ref: '#/components/schemas/QualityMetricEnum'
          default: agreement
          description: |-
            agreement: share of the annotator's votes matching the pair's outcome (as of the snapshot); loo_agreement: the dashboard's agreement with the other voters' majority; honeypot: honeypot accuracy.

            * `agreement` - agreement
            * `loo_agreement` - loo_agreement
            * `honeypot` - honeypot
        voters:
          allOf:
          - $ref: '#/components/schemas/VotersEnum'
          default: all
          description: |-
            all: every pair; human: only pairs no synthetic annotator voted on; synthetic: only pairs labelled by synthetic annotators alone.

            * `all` - all
            * `human` - human
            * `synthetic` - synthetic
        created_after:
          type: string
          format: date-time
          nullable: true
          description: Preferences aggregated at or after this.
        created_before:
          type: string
          format: date-time
          nullable: true
          description: Preferences aggregated before this.
        format:
          allOf:
          - $ref: '#/components/schemas/FormatEnum'
          default: jsonl
    ExportStatusEnum:
      enum:
      - pending
      - running
      - ready
      - failed
      type: string
      description: |-
        * `pending` - Pending
        * `running` - Running
        * `ready` - Ready
        * `failed` - Failed
    FormatEnum:
      enum:
      - jsonl
      - parquet
      type: string
      description: |-
        * `jsonl` - JSONL + per-segment .npz, zipped
        * `parquet` - Parquet tables, zipped
    Item:
      type: object
      description: 'One test item as the player shows it: no answer, no gold id, no
        clip name.'
      properties:
        token:
          type: string
          format: uuid
        position:
          type: integer
        left:
          $ref: '#/components/schemas/ItemMedia'
        right:
          $ref: '#/components/schemas/ItemMedia'
        fps:
          type: integer
        duration_s:
          type: number
          format: double
      required:
      - duration_s
      - fps
      - left
      - position
      - right
      - token
    ItemAnswerInputRequest:
      type: object
      properties:
        choice:
          $ref: '#/components/schemas/ScreenChoiceEnum'
        decision_ms:
          type: integer
          minimum: 0
          nullable: true
      required:
      - choice
    ItemAnswerOutput:
      type: object
      properties:
        answered:
          type: integer
        total:
          type: integer
      required:
      - answered
      - total
    ItemMedia:
      type: object
      description: 'Media URLs of one side of an item: opaque, for this item and this
        annotator only, until it is answered.'
      properties:
        video:
          type: string
        poster:
          type: string
      required:
      - poster
      - video
    ItemNextOutput:
      type: object
      properties:
        done:
          type: boolean
          description: 'Every item is answered: submit the test.'
        answered:
          type: integer
        total:
          type: integer
        item:
          allOf:
          - $ref: '#/components/schemas/Item'
          nullable: true
      required:
      - answered
      - done
      - item
      - total
    JudgementListOutput:
      type: object
      properties:
        id:
          type: integer
        pair:
          type: integer
        annotator:
          type: string
          description: A stable per-project pseudonym, never the user id or name.
        choice:
          allOf:
          - $ref: '#/components/schemas/SegmentChoiceEnum'
          description: |-
            In segment terms.

            * `a` - A better
            * `b` - B better
            * `equal` - About equal
            * `cant_tell` - Can't tell
        left_is_a:
          type: boolean
          description: 'Screen order: segment A was shown on the left.'
        decision_ms:
          type: integer
          nullable: true
        late:
          type: boolean
        created_at:
          type: string
          format: date-time
      required:
      - annotator
      - choice
      - created_at
      - decision_ms
      - id
      - late
      - left_is_a
      - pair
    JudgementSubmitInputRequest:
      type: object
      properties:
        assignment:
          type: string
          format: uuid
        choice:
          $ref: '#/components/schemas/ScreenChoiceEnum'
        client_id:
          type: string
          format: uuid
        decision_ms:
          type: integer
          maximum: 86400000
          minimum: 0
          nullable: true
      required:
      - assignment
      - choice
      - client_id
    JudgementSubmitOutput:
      type: object
      properties:
        status:
          $ref: '#/components/schemas/JudgementSubmitOutputStatusEnum'
      required:
      - status
    JudgementSubmitOutputStatusEnum:
      enum:
      - stored
      - duplicate
      type: string
      description: |-
        * `stored` - stored
        * `duplicate` - duplicate
    LeaseReleaseInputRequest:
      type: object
      properties:
        assignments:
          type: array
          items:
            type: string
            format: uuid
          maxItems: 20
      required:
      - assignments
    LeaseReleaseOutput:
      type: object
      properties:
        released:
          type: integer
          description: Leases given back; answered, expired or others' are skipped.
      required:
      - released
    PaginatedExportList:
      type: object
      required:
      - count
      - results
      properties:
        count:
          type: integer
          example: 123
        next:
          type: string
          nullable: true
          format: uri
          example: http://api.example.org/accounts/?offset=400&limit=100
        previous:
          type: string
          nullable: true
          format: uri
          example: http://api.example.org/accounts/?offset=200&limit=100
        results:
          type: array
          items:
            $ref: '#/components/schemas/Export'
    PaginatedJudgementListOutputList:
      type: object
      required:
      - count
      - results
      properties:
        count:
          type: integer
          example: 123
        next:
          type: string
          nullable: true
          format: uri
          example: http://api.example.org/accounts/?offset=400&limit=100
        previous:
          type: string
          nullable: true
          format: uri
          example: http://api.example.org/accounts/?offset=200&limit=100
        results:
          type: array
          items:
            $ref: '#/components/schemas/JudgementListOutput'
    PaginatedPairList:
      type: object
      required:
      - count
      - results
      properties:
        count:
          type: integer
          example: 123
        next:
          type: string
          nullable: true
          format: uri
          example: http://api.example.org/accounts/?offset=400&limit=100
        previous:
          type: string
          nullable: true
          format: uri
          example: http://api.example.org/accounts/?offset=200&limit=100
        results:
          type: array
          items:
            $ref: '#/components/schemas/Pair'
    PaginatedPreferenceList:
      type: object
      required:
      - count
      - results
      properties:
        count:
          type: integer
          example: 123
        next:
          type: string
          nullable: true
          format: uri
          example: http://api.example.org/accounts/?offset=400&limit=100
        previous:
          type: string
          nullable: true
          format: uri
          example: http://api.example.org/accounts/?offset=200&limit=100
        results:
          type: array
          items:
            $ref: '#/components/schemas/Preference'
    PaginatedProjectList:
      type: object
      required:
      - count
      - results
      properties:
        count:
          type: integer
          example: 123
        next:
          type: string
          nullable: true
          format: uri
          example: http://api.example.org/accounts/?offset=400&limit=100
        previous:
          type: string
          nullable: true
          format: uri
          example: http://api.example.org/accounts/?offset=200&limit=100
        results:
          type: array
          items:
            $ref: '#/components/schemas/Project'
    PaginatedRunList:
      type: object
      required:
      - count
      - results
      properties:
        count:
          type: integer
          example: 123
        next:
          type: string
          nullable: true
          format: uri
          example: http://api.example.org/accounts/?offset=400&limit=100
        previous:
          type: string
          nullable: true
          format: uri
          example: http://api.example.org/accounts/?offset=200&limit=100
        results:
          type: array
          items:
            $ref: '#/components/schemas/Run'
    PaginatedSegmentList:
      type: object
      required:
      - count
      - results
      properties:
        count:
          type: integer
          example: 123
        next:
          type: string
          nullable: true
          format: uri
          example: http://api.example.org/accounts/?offset=400&limit=100
        previous:
          type: string
          nullable: true
          format: uri
          example: http://api.example.org/accounts/?offset=200&limit=100
        results:
          type: array
          items:
            $ref: '#/components/schemas/Segment'
    Pair:
      type: object
      description: A pair to compare, its votes and (once complete) its preference.
      properties:
        id:
          type: integer
        kind:
          type: string
        segment_a:
          type: integer
        segment_b:
          type: integer
        state:
          type: string
        votes:
          type: integer
        required_votes:
          type: integer
        priority:
          type: number
          format: double
        outcome:
          type: string
          nullable: true
        mu:
          type: array
          items:
            type: number
            format: double
          nullable: true
        agreement:
          type: number
          format: double
          nullable: true
        created_at:
          type: string
          format: date-time
        completed_at:
          type: string
          format: date-time
          nullable: true
      required:
      - agreement
      - completed_at
      - created_at
      - id
      - kind
      - mu
      - outcome
      - priority
      - required_votes
      - segment_a
      - segment_b
      - state
      - votes
    PairNextOutput:
      type: object
      properties:
        assignment:
          type: string
          format: uuid
        expires_at:
          type: string
          format: date-time
        left:
          $ref: '#/components/schemas/ClipMedia'
        right:
          $ref: '#/components/schemas/ClipMedia'
        fps:
          type: integer
        duration_s:
          type: number
          format: double
        n_frames:
          type: integer
      required:
      - assignment
      - duration_s
      - expires_at
      - fps
      - left
      - n_frames
      - right
    PatchedProjectQuotasInputRequest:
      type: object
      properties:
        max_upload_mib:
          type: integer
          minimum: 1
        max_segments_per_upload:
          type: integer
          maximum: 100000
          minimum: 1
        max_segments:
          type: integer
          maximum: 10000000
          minimum: 1
        max_render_frames_queued:
          type: integer
          maximum: 100000000
          minimum: 1
    Preference:
      type: object
      description: 'The aggregate of a complete pair: one line of a dataset.'
      properties:
        pair_id:
          type: integer
        kind:
          type: string
        segment_a:
          type: integer
        segment_b:
          type: integer
        outcome:
          type: string
          description: a, b, equal, incomparable (can't-tell majority) or split.
        mu:
          type: array
          items:
            type: number
            format: double
          nullable: true
          description: '[mu_a, mu_b]: [1,0], [0,1], [0.5,0.5]; null when unusable
            for training.'
        votes:
          $ref: '#/components/schemas/Votes'
        agreement:
          type: number
          format: double
          description: Share of votes for the outcome (1.0 is unanimous).
        annotators:
          type: array
          items:
            type: string
          description: Per-project pseudonyms of the voters.
        method:
          type: string
        created_at:
          type: string
          format: date-time
      required:
      - agreement
      - annotators
      - created_at
      - kind
      - method
      - mu
      - outcome
      - pair_id
      - segment_a
      - segment_b
      - votes
    Project:
      type: object
      description: A project with its sizes.
      properties:
        id:
          type: integer
        name:
          type: string
        environment:
          type: string
        status:
          type: string
        segment_seconds:
          type: number
          format: double
        fps:
          type: integer
        votes_per_pair:
          type: integer
        selection_strategy:
          type: string
        spec:
          $ref: '#/components/schemas/EnvSpec'
        n_trajectories:
          type: integer
        n_segments:
          type: integer
        n_clips_ready:
          type: integer
        n_pairs:
          type: integer
        n_preferences:
          type: integer
        created_at:
          type: string
          format: date-time
      required:
      - created_at
      - environment
      - fps
      - id
      - n_clips_ready
      - n_pairs
      - n_preferences
      - n_segments
      - n_trajectories
      - name
      - segment_seconds
      - selection_strategy
      - spec
      - status
      - votes_per_pair
    ProjectQuotas:
      type: object
      description: A project's quotas, the site's upload limit and what the project
        uses now.
      properties:
        max_upload_mib:
          type: integer
          description: Largest trajectory file one upload may send, in MiB (the site's
            CLIPWISE_UPLOAD_MAX_BYTES caps it). Default 50.
        max_segments_per_upload:
          type: integer
          description: Most segments (and clips to render) one trajectory may make;
            a longer one is refused. Default 200.
        max_segments:
          type: integer
          description: Most segments the project may hold; an upload or rollout that
            would go over is refused. Default 20,000.
        max_render_frames_queued:
          type: integer
          description: Most video frames the project's clips waiting for a render
            worker may add up to (36,000 frames are 800 clips of 1.5 s at 30 fps);
            new work is refused until the queue drains. Default 36,000.
        site_max_upload_mib:
          type: integer
          description: The most max_upload_mib may be (CLIPWISE_UPLOAD_MAX_BYTES).
        usage:
          $ref: '#/components/schemas/QuotaUsage'
      required:
      - max_render_frames_queued
      - max_segments
      - max_segments_per_upload
      - max_upload_mib
      - site_max_upload_mib
      - usage
    QualityMetricEnum:
      enum:
      - agreement
      - loo_agreement
      - honeypot
      type: string
      description: |-
        * `agreement` - agreement
        * `loo_agreement` - loo_agreement
        * `honeypot` - honeypot
    QuotaUsage:
      type: object
      description: What the project holds against its totals now.
      properties:
        segments:
          type: integer
          description: Segments in the project (against max_segments).
        render_frames_queued:
          type: integer
          description: Video frames of clips pending or rendering (against max_render_frames_queued).
      required:
      - render_frames_queued
      - segments
    Run:
      type: object
      description: 'A training run: its settings, progress, per-epoch metrics and,
        once it succeeded, its bundle.'
      properties:
        id:
          type: integer
        project:
          type: integer
        architecture:
          $ref: '#/components/schemas/ArchitectureEnum'
        encoder_mode:
          $ref: '#/components/schemas/EncoderModeEnum'
        ensemble_size:
          type: integer
        hyperparameters:
          type: object
          additionalProperties: {}
        label_filter:
          type: string
        voters:
          type: string
          description: 'all, human or synthetic: whose labels the run trains on.'
        base_run:
          type: integer
          nullable: true
        init_from:
          type: integer
          nullable: true
        status:
          $ref: '#/components/schemas/RunStatusEnum'
        cancel_requested:
          type: boolean
        epoch:
          type: integer
          description: Epochs done so far.
        max_epochs:
          type: integer
        progress:
          type: number
          format: double
          description: epoch / max_epochs while training (early stopping may end sooner);
            1 once finished.
        history:
          type: array
          items:
            type: object
            additionalProperties: {}
          description: Per-epoch metrics (train/loss, val/accuracy, ...).
        metrics:
          type: object
          additionalProperties: {}
          description: Evaluation of the finished run (eval/accuracy, eval/usable,
            ...).
        usable:
          type: boolean
          description: Held-out accuracy above 75%, or, for a run from a usable run
            (init_from), no worse than that run on the new held-out pairs.
        n_preferences:
          type: integer
        label_counts:
          type: object
          additionalProperties: {}
        error:
          type: string
        bundle:
          type: string
          format: uri
          nullable: true
          description: Download link of the bundle zip, once the run succeeded.
        created_at:
          type: string
          format: date-time
        started_at:
          type: string
          format: date-time
          nullable: true
        finished_at:
          type: string
          format: date-time
          nullable: true
      required:
      - architecture
      - base_run
      - bundle
      - cancel_requested
      - created_at
      - encoder_mode
      - ensemble_size
      - epoch
      - error
      - finished_at
      - history
      - hyperparameters
      - id
      - init_from
      - label_counts
      - label_filter
      - max_epochs
      - metrics
      - n_preferences
      - progress
      - project
      - started_at
      - status
      - usable
      - voters
    RunStartInputRequest:
      type: object
      properties:
        architecture:
          allOf:
          - $ref: '#/components/schemas/ArchitectureEnum'
          default: mlp
        ensemble_size:
          type: integer
          maximum: 16
          minimum: 1
          default: 3
        label_filter:
          allOf:
          - $ref: '#/components/schemas/AgreementEnum'
          default: majority
        voters:
          allOf:
          - $ref: '#/components/schemas/VotersEnum'
          default: all
          description: |-
            Train on pairs labelled by anyone (all), only by people (human), or only by synthetic annotators (synthetic).

            * `all` - all
            * `human` - human
            * `synthetic` - synthetic
        encoder_mode:
          allOf:
          - $ref: '#/components/schemas/EncoderModeEnum'
          default: frozen
        hyperparameters:
          type: object
          additionalProperties: {}
          description: 'Overrides of: lr, batch_size, max_epochs, patience, val_fraction,
            noise, weight_decay, seed, refit, head_only. Bounds: lr above 0 and at
            most 1; batch_size at least 1; max_epochs between 1 and 10000; patience
            at least 1; val_fraction at least 0 and below 1; noise at least 0 and
            below 1 (the share of answers taken as random); weight_decay at least
            0.'
        base_run:
          type: integer
          maximum: 9223372036854775807
          minimum: 1
          format: int64
          nullable: true
          description: A finished run whose reward is added as a frozen bias.
        init_from:
          type: integer
          maximum: 9223372036854775807
          minimum: 1
          format: int64
          nullable: true
          description: 'A finished run to go on from: its head only, or every layer
            with hyperparameters {"head_only": false} (continual training). Only pairs
            labelled after it are held out.'
    RunStatusEnum:
      enum:
      - queued
      - running
      - succeeded
      - failed
      - cancelled
      type: string
      description: |-
        * `queued` - Queued
        * `running` - Running
        * `succeeded` - Succeeded
        * `failed` - Failed
        * `cancelled` - Cancelled
    ScreenChoiceEnum:
      enum:
      - left
      - right
      - equal
      - cant_tell
      type: string
      description: |-
        * `left` - left
        * `right` - right
        * `equal` - equal
        * `cant_tell` - cant_tell
    Segment:
      type: object
      description: A window of a trajectory, with its clip.
      properties:
        id:
          type: integer
        project:
          type: integer
        trajectory:
          type: integer
        start:
          type: integer
        length:
          type: integer
        true_return:
          type: number
          format: double
          nullable: true
        success:
          type: boolean
          nullable: true
        clip:
          allOf:
          - $ref: '#/components/schemas/Clip'
          nullable: true
      required:
      - clip
      - id
      - length
      - project
      - start
      - success
      - trajectory
      - true_return
    SegmentChoiceEnum:
      enum:
      - a
      - b
      - equal
      - cant_tell
      type: string
      description: |-
        * `a` - A better
        * `b` - B better
        * `equal` - About equal
        * `cant_tell` - Can't tell
    SourceEnum:
      enum:
      - random
      - scripted
      - policy
      - teleop
      - upload
      type: string
      description: |-
        * `random` - Uniform random policy
        * `scripted` - Scripted gait
        * `policy` - Policy checkpoint
        * `teleop` - Teleoperation
        * `upload` - Upload
    Trajectory:
      type: object
      description: A stored trajectory, its segments and how far their clips are.
      properties:
        id:
          type: integer
        project:
          type: integer
        source:
          type: string
        length:
          type: integer
        sha256:
          type: string
        policy_name:
          type: string
        training_step:
          type: integer
          nullable: true
        true_return:
          type: number
          format: double
          nullable: true
        segments:
          type: array
          items:
            type: integer
          description: Segment ids, in time order.
        status:
          allOf:
          - $ref: '#/components/schemas/TrajectoryStatusEnum'
          description: |-
            rendering: clips pending; ready: all clips ready; failed: some failed.

            * `rendering` - rendering
            * `ready` - ready
            * `failed` - failed
        clips:
          $ref: '#/components/schemas/ClipCounts'
        created_at:
          type: string
          format: date-time
      required:
      - clips
      - created_at
      - id
      - length
      - policy_name
      - project
      - segments
      - sha256
      - source
      - status
      - training_step
      - true_return
    TrajectoryStatusEnum:
      enum:
      - rendering
      - ready
      - failed
      type: string
      description: |-
        * `rendering` - rendering
        * `ready` - ready
        * `failed` - failed
    TrajectoryUploadInputRequest:
      type: object
      properties:
        file:
          type: string
          format: binary
          description: qpos (T,nq), qvel (T,nv), observations (T,obs_dim), actions
            (T,act_dim); rewards, successes (T,) optional.
        source:
          allOf:
          - $ref: '#/components/schemas/SourceEnum'
          default: policy
        policy_name:
          type: string
          default: ''
          maxLength: 200
        training_step:
          type: integer
          maximum: 9223372036854775807
          minimum: 0
          format: int64
          nullable: true
        metadata:
          description: 'A JSON object, sent as a string: at most 20 levels deep and
            64 KiB, no NUL characters or lone surrogates.'
        accept_warnings:
          type: boolean
          default: false
          description: Store the trajectory even if its states look implausible; without
            it such an upload is refused with code implausible_states and the warnings
            in detail.
      required:
      - file
    TrajectoryUploaded:
      type: object
      description: The stored trajectory, with the plausibility warnings the uploader
        accepted.
      properties:
        id:
          type: integer
        project:
          type: integer
        source:
          type: string
        length:
          type: integer
        sha256:
          type: string
        policy_name:
          type: string
        training_step:
          type: integer
          nullable: true
        true_return:
          type: number
          format: double
          nullable: true
        segments:
          type: array
          items:
            type: integer
          description: Segment ids, in time order.
        status:
          allOf:
          - $ref: '#/components/schemas/TrajectoryStatusEnum'
          description: |-
            rendering: clips pending; ready: all clips ready; failed: some failed.

            * `rendering` - rendering
            * `ready` - ready
            * `failed` - failed
        clips:
          $ref: '#/components/schemas/ClipCounts'
        created_at:
          type: string
          format: date-time
        warnings:
          type: array
          items:
            type: string
          description: What looked implausible in the states (joints far outside their
            limits, a body height the robot never reaches), accepted with accept_warnings;
            empty when nothing did.
      required:
      - clips
      - created_at
      - id
      - length
      - policy_name
      - project
      - segments
      - sha256
      - source
      - status
      - training_step
      - true_return
      - warnings
    VotersEnum:
      enum:
      - all
      - human
      - synthetic
      type: string
      description: |-
        * `all` - all
        * `human` - human
        * `synthetic` - synthetic
    Votes:
      type: object
      description: Votes by answer, in segment terms.
      properties:
        a:
          type: integer
        b:
          type: integer
        equal:
          type: integer
        cant_tell:
          type: integer
      required:
      - a
      - b
      - cant_tell
      - equal
  securitySchemes:
    cookieAuth:
      type: apiKey
      in: cookie
      name: sessionid
    tokenAuth:
      type: apiKey
      in: header
      name: Authorization
      description: '`Token <secret>` (or `Bearer <secret>`), from the API tokens page
        (/account/api-tokens/).'
