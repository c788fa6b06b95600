//! Whether this process was started by an MPI launcher.

/// Process-manager variables that MPI launchers set in every process they start:
/// MPICH's and Intel MPI's hydra and Slurm's PMI-1/PMI-2 (`PMI_*`), PMIx (Open MPI 5,
/// Slurm `--mpi=pmix`) and Open MPI's own `OMPI_COMM_WORLD_SIZE`.
pub const LAUNCHER_VARIABLES: &[&str] = &["PMI_RANK", "PMI_SIZE", "PMI_FD", "PMI_PORT", "PMIX_RANK", "OMPI_COMM_WORLD_SIZE"];

/// Whether a process whose environment `var` looks up was started by an MPI launcher
/// (`mpiexec`, `mpirun`, `srun`): one of [`LAUNCHER_VARIABLES`] is set.
///
/// ```
/// use femor_distmat::launcher::started_by_mpi_launcher;
/// assert!(started_by_mpi_launcher(|v| (v == "PMI_RANK").then(|| "0".to_string())));
/// assert!(!started_by_mpi_launcher(|_| None));
/// ```
pub fn started_by_mpi_launcher(var: impl Fn(&str) -> Option<String>) -> bool {
    LAUNCHER_VARIABLES.iter().any(|v| var(v).is_some())
}
