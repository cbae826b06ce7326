// Internal: the Store methods every back end writes in its own SQL (the others are
// StoreCore's, store_core.h), declared once and included inside each back end's class body
// (sqlite_store_impl.h, pg_store_impl.h). Not a header of its own: no guard, no includes.

// --- Jobs ------------------------------------------------------------------------------------

Result<JobPage> ListJobs(const JobFilter& filter) override;

using Store::ClaimNextJob;
Result<std::optional<JobRecord>> ClaimNextJob(const std::string& worker_id, double lease_seconds,
                                              double now, const ClaimScope& scope) override;

Status RenewLease(const std::string& job_id, int attempt, const std::string& worker_id,
                  double new_deadline) override;

Result<bool> UpdateProgress(const std::string& job_id, int attempt,
                            const std::string& progress_json) override;

Status CompleteJob(const std::string& job_id, int attempt, const JobOutcome& o) override;

Result<JobRecord> RequestCancel(const std::string& job_id) override;

Result<std::vector<Lease>> RunningLeases() override;

Status ReleaseJob(const std::string& job_id, int attempt, const std::string& worker_id,
                  const std::string& note) override;

Result<std::map<std::string, int64_t>> CountJobsByStatus() override;

Result<int64_t> QueueDepth() override;

Result<JobStatistics> JobStats(const std::vector<double>& bounds) override;

// --- Results ---------------------------------------------------------------------------------

Result<Trajectory> GetTrajectory(const std::string& job_id, const std::string& name) override;

Result<std::vector<Trajectory>> ListTrajectories(const std::string& job_id) override;

Result<std::vector<double>> ReadTrajectoryColumn(const std::string& job_id,
                                                 const std::string& name, int column,
                                                 int64_t first_row, int64_t count) override;

Result<Model> GetModel(const std::string& model_id) override;

Result<std::vector<Model>> ListModels(const std::string& job_id) override;

Result<std::map<std::string, double>> GetMetrics(const std::string& job_id) override;

Result<Artifact> GetArtifact(const std::string& job_id, const std::string& name) override;

Result<std::vector<ArtifactInfo>> ListArtifacts(const std::string& job_id) override;

// --- Datasets --------------------------------------------------------------------------------

Result<Dataset> GetDataset(const std::string& dataset_id) override;

Result<std::vector<Dataset>> ListDatasets() override;

// --- Copies ----------------------------------------------------------------------------------

Status ImportJob(const JobRecord& job, const JobOutcome& results) override;

Status ImportDataset(const Dataset& d) override;

// --- Maintenance -----------------------------------------------------------------------------

Result<int> SchemaVersion() override;

// What the store promises about its rows (SQLite also checks its pages; PostgreSQL checks its
// own).
Result<std::string> IntegrityCheck() override;
