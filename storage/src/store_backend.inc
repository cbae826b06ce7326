// Internal: the SQL each back end writes for the Store methods StoreCore guards and checks
// (store_core.h: Name() calls B().SqlName() inside its guard, with its arguments checked),
// declared once and included inside each back end's class body (sqlite_store_impl.h,
// pg_store_impl.h). Not a header of its own: no guard, no includes.

// --- Jobs ------------------------------------------------------------------------------------

Result<JobPage> SqlListJobs(const JobFilter& filter);

Result<std::optional<JobRecord>> SqlClaimNextJob(const std::string& worker_id, double lease_seconds,
                                              double now, const ClaimScope& scope);

Status SqlRenewLease(const std::string& job_id, int attempt, const std::string& worker_id,
                  double new_deadline);

Result<bool> SqlUpdateProgress(const std::string& job_id, int attempt,
                            const std::string& progress_json);

Status SqlCompleteJob(const std::string& job_id, int attempt, const JobOutcome& o);

Result<JobRecord> SqlRequestCancel(const std::string& job_id);

Result<std::vector<Lease>> SqlRunningLeases();

Status SqlReleaseJob(const std::string& job_id, int attempt, const std::string& worker_id,
                  const std::string& note);

Result<std::map<std::string, int64_t>> SqlCountJobsByStatus();

Result<int64_t> SqlQueueDepth();

Result<JobStatistics> SqlJobStats(const std::vector<double>& bounds);

// --- Results ---------------------------------------------------------------------------------

Result<Trajectory> SqlGetTrajectory(const std::string& job_id, const std::string& name);

Result<std::vector<Trajectory>> SqlListTrajectories(const std::string& job_id);

Result<std::vector<double>> SqlReadTrajectoryColumn(const std::string& job_id,
                                                 const std::string& name, int column,
                                                 int64_t first_row, int64_t count);

Result<Model> SqlGetModel(const std::string& model_id);

Result<std::vector<Model>> SqlListModels(const std::string& job_id);

Result<std::map<std::string, double>> SqlGetMetrics(const std::string& job_id);

Result<Artifact> SqlGetArtifact(const std::string& job_id, const std::string& name);

Result<std::vector<ArtifactInfo>> SqlListArtifacts(const std::string& job_id);

// --- Datasets --------------------------------------------------------------------------------

Result<Dataset> SqlGetDataset(const std::string& dataset_id);

Result<std::vector<Dataset>> SqlListDatasets();

// --- Copies ----------------------------------------------------------------------------------

Status SqlImportJob(const JobRecord& job, const JobOutcome& results);


// --- Maintenance -----------------------------------------------------------------------------

Result<int> SqlSchemaVersion();

// What the store promises about its rows (SQLite also checks its pages; PostgreSQL checks its
// own).
Result<std::string> SqlIntegrityCheck();
