//! Everything the command line prints on standard output: the one writer and the tables of runs,
//! generation summaries and genomes (or their JSON).

use std::io::Write;
use std::path::Path;

use anyhow::Result;
use evoadapt_coordinator::model::{GenerationSummary, GenomeRecord, RunInfo, RunStatus};
use evoadapt_coordinator::store::{CampaignInfo, Tainted};
use evoadapt_sim::GENE_NAMES;

use crate::exit::CliError;

/// Writes a line to standard output through [`write_stdout`]; evaluates to its `Result`.
macro_rules! outln {
    ($($arg:tt)*) => {
        $crate::output::write_stdout(&format!("{}\n", format_args!($($arg)*)))
    };
}
pub(crate) use outln;

/// Writes to standard output. When the reader has gone (`evoadapt runs | head`) the error says so, and the
/// command ends quietly with success, as command-line tools do on SIGPIPE.
pub fn write_stdout(text: &str) -> Result<()> {
    let mut out = std::io::stdout().lock();
    match out.write_all(text.as_bytes()).and_then(|()| out.flush()) {
        Ok(()) => Ok(()),
        Err(e) if e.kind() == std::io::ErrorKind::BrokenPipe => Err(CliError::reader_gone().into()),
        Err(e) => Err(CliError::failure(format!("cannot write to standard output: {e}")).into()),
    }
}

/// `text` with its control characters escaped (`\u{1b}` for ESC), for a terminal: a name or a reason
/// someone else chose must not clear the screen, move the cursor or plant a hyperlink.
pub fn printable(text: &str) -> std::borrow::Cow<'_, str> {
    if !text.chars().any(char::is_control) {
        return std::borrow::Cow::Borrowed(text);
    }
    let mut out = String::with_capacity(text.len() + 8);
    for c in text.chars() {
        if c.is_control() {
            out.push_str(&format!("\\u{{{:x}}}", u32::from(c)));
        } else {
            out.push(c);
        }
    }
    std::borrow::Cow::Owned(out)
}

/// Prints campaigns as a table or JSON.
pub fn print_campaigns(campaigns: &[CampaignInfo], json: bool) -> Result<()> {
    if json {
        return outln!("{}", serde_json::to_string_pretty(campaigns)?);
    }
    outln!("{:<9} {:<24} {:>6} {:>6}  created", "campaign", "name", "runs", "ended")?;
    for c in campaigns {
        outln!("{:<9} {:<24} {:>6} {:>6}  {}", c.campaign_id, printable(&c.name), c.runs, c.ended_runs, c.created_at)?;
    }
    Ok(())
}

/// Prints runs as a table or JSON.
pub fn print_runs(runs: &[RunInfo], json: bool) -> Result<()> {
    if json {
        return outln!("{}", serde_json::to_string_pretty(runs)?);
    }
    outln!(
        "{:<6} {:<9} {:>6} {:>5} {:>8} {:<10} {:>12} {:>12}",
        "run",
        "campaign",
        "seed",
        "path",
        "variant",
        "status",
        "generations",
        "best"
    )?;
    for r in runs {
        outln!(
            "{:<6} {:<9} {:>6} {:>5} {:>8} {:<10} {:>5}/{:<6} {:>12}",
            r.run_id,
            r.campaign_id,
            r.seed,
            r.path_index,
            r.variant_index,
            r.status.name(),
            r.generations_done,
            r.generations,
            r.best_fitness.map(|f| format!("{f:.3}")).unwrap_or_else(|| "-".into())
        )?;
    }
    for r in runs {
        if let Some(failure) = &r.failure {
            outln!("run {} failed: {}", r.run_id, printable(failure))?;
        }
        if let Some(held) = r.cannot_continue() {
            outln!("{}", printable(&held))?;
        }
    }
    Ok(())
}

/// Prints a run's fitness history as a table or JSON.
pub fn print_history(history: &[GenerationSummary], json: bool) -> Result<()> {
    if json {
        return outln!("{}", serde_json::to_string_pretty(history)?);
    }
    outln!("{:>10} {:>10} {:>10} {:>10} {:>10}  best genome", "generation", "best", "mean", "min", "std")?;
    for g in history {
        outln!(
            "{:>10} {:>10.3} {:>10.3} {:>10.3} {:>10.3}  {}",
            g.generation,
            g.best_fitness,
            g.mean_fitness,
            g.min_fitness,
            g.std_fitness,
            g.best_genome_id
        )?;
    }
    Ok(())
}

/// Prints an audit: each tainted result, or that there is none.
pub fn print_audit(run: u64, tainted: &[Tainted], json: bool) -> Result<()> {
    if json {
        return outln!("{}", serde_json::to_string_pretty(tainted)?);
    }
    if tainted.is_empty() {
        return outln!(
            "run {run}: nothing tainted (no unconfirmed result of a quarantined worker in a completed generation)"
        );
    }
    outln!("{:>10} {:>16} {:>9}  worker", "generation", "genome", "scenario")?;
    for t in tainted {
        outln!("{:>10} {:>16} {:>9}  {}", t.generation, t.genome_id, t.scenario_index, t.worker_id)?;
    }
    Ok(())
}

/// Prints genomes with their lineage links and genes, or JSON.
/// Which adapter a run reports and on what it was chosen, before its genomes ranked by training fitness.
pub fn print_reported(run: &RunInfo, by_training: bool) -> Result<()> {
    match (run.validated_genome_id, run.validation_fitness) {
        (Some(genome), Some(fitness)) if by_training => outln!(
            "run {} reports genome {genome}: validation fitness {fitness:.3} on scenarios the GA never saw; by \
             training fitness:",
            run.run_id
        ),
        (Some(genome), Some(fitness)) => outln!(
            "run {} reports genome {genome}: validation fitness {fitness:.3} on scenarios the GA never saw; it \
             comes first, then the others by training fitness:",
            run.run_id
        ),
        _ if run.status == RunStatus::Finished => {
            outln!(
                "run {} was not validated (validation off, or finished before it existed); by training fitness:",
                run.run_id
            )
        }
        _ => outln!("run {} is not finished: it is validated when it is; by training fitness so far:", run.run_id),
    }
}

pub fn print_genomes(genomes: &[GenomeRecord], json: bool) -> Result<()> {
    if json {
        return outln!("{}", serde_json::to_string_pretty(genomes)?);
    }
    for g in genomes {
        let genes: Vec<String> =
            GENE_NAMES.iter().zip(g.genes.to_array()).map(|(n, v)| format!("{n}={v:.4}")).collect();
        outln!(
            "genome {} run {} gen {} {} parents {:?} fitness {} on {} scenarios",
            g.genome_id,
            g.run_id,
            g.generation,
            g.operator,
            g.parent_ids,
            g.fitness.map(|f| format!("{f:.3}")).unwrap_or_else(|| "-".into()),
            g.evaluations
        )?;
        outln!("  {}", genes.join(" "))?;
    }
    Ok(())
}

/// Writes a file the user asked for; a failure is a runtime failure (exit 1).
pub fn write_file(path: &Path, contents: impl AsRef<[u8]>) -> Result<()> {
    std::fs::write(path, contents)
        .map_err(|e| CliError::failure(format!("cannot write {}: {e}", path.display())).into())
}

/// CSV text: a header and rows, fields quoted when they contain a comma or a quote.
pub fn csv(header: &[&str], rows: impl Iterator<Item = Vec<String>>) -> String {
    let quote = |f: &str| {
        if f.contains([',', '"', '\n']) { format!("\"{}\"", f.replace('"', "\"\"")) } else { f.to_owned() }
    };
    let mut out = header.join(",");
    out.push('\n');
    for row in rows {
        out.push_str(&row.iter().map(|f| quote(f)).collect::<Vec<_>>().join(","));
        out.push('\n');
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn names_reach_the_terminal_without_their_control_characters() {
        assert_eq!(printable("paper"), "paper");
        assert_eq!(printable("x\x1b[2Jy"), "x\\u{1b}[2Jy", "no screen clearing");
        assert_eq!(
            printable("a\x1b]8;;http://evil.example\x07b"),
            "a\\u{1b}]8;;http://evil.example\\u{7}b",
            "no hyperlink"
        );
        assert_eq!(printable("tab\there\u{9b}"), "tab\\u{9}here\\u{9b}", "C1 controls too");
        assert_eq!(printable("über"), "über");
    }
}
