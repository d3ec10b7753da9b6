//! The Slurm pipeline of `deploy/slurm/` on a real one-node cluster ([`cluster`]). The pipeline
//! runs the tiny model over the sample photos and must give `reconstruct`'s bytes; with a chunk
//! job failing, it writes nothing, and submitted again it runs only that chunk and gives the
//! same bytes; a one-chunk plan, a missing photo and a failing plan are run too.
//!
//! Needs Slurm and munge (Debian: `apt-get install slurm-wlm munge`) and root (slurmd runs the
//! jobs as their user); without them a loud skip, or a failure under `CI=true`.

mod cluster;

use std::fs;
use std::path::Path;
use std::process::Output;
use std::time::{Duration, Instant};

use crate::common::{davggt_cmd, json};
use crate::stages::{SETTINGS, assert_same_results, model, ok, samples};
use cluster::{Cluster, OTHER_PARTITION, tools, wait_until};

/// One of the stages test's settings (`--size`, `--seed`, …).
fn setting(name: &str) -> &'static str {
    let i = SETTINGS.iter().position(|s| *s == name).unwrap();
    SETTINGS[i + 1]
}

/// `davggt reconstruct` of the photos into `out` with the stages test's settings but
/// `--chunk-size`; returns the chunk count.
fn reconstruct(model: &[String], out: &Path, chunk_size: &str) -> u64 {
    let (s, o) = (samples().display().to_string(), out.display().to_string());
    let mut args = vec!["reconstruct", &s, "--out", &o, "--no-progress"];
    for pair in SETTINGS.chunks(2) {
        args.push(pair[0]);
        args.push(if pair[0] == "--chunk-size" {
            chunk_size
        } else {
            pair[1]
        });
    }
    args.extend(model.iter().map(String::as_str));
    ok(&crate::common::davggt(&args));
    json(&out.join("summary.json"))["chunk_count"]
        .as_u64()
        .unwrap()
}

/// `deploy/slurm/submit.sh WORK OUT PHOTO` with the tiny model and the stages test's settings,
/// `vars` (`CHUNK_SIZE`, `CHUNKS_PER_TASK`, …) set on top.
fn submit(
    c: &Cluster,
    model: &[String],
    (work, out, photos): (&Path, &Path, &Path),
    vars: &[(&str, &str)],
) -> Output {
    assert_eq!((&*model[0], &*model[2]), ("--config", "--weights"));
    let script = Path::new(env!("CARGO_MANIFEST_DIR")).join("deploy/slurm/submit.sh");
    let mut cmd = c.command(&script);
    // The jobs get davggt's test environment (offline, no weights of the caller's).
    let env = davggt_cmd();
    for (k, v) in env.get_envs() {
        match v {
            Some(v) => cmd.env(k, v),
            None => cmd.env_remove(k),
        };
    }
    // None of the caller's settings of the script's variables.
    for v in script_variables(&script) {
        cmd.env_remove(v);
    }
    cmd.env("DAVGGT", env!("CARGO_BIN_EXE_davggt"))
        .env("CONFIG", &model[1])
        .env("WEIGHTS", &model[3])
        .env("GPUS_PER_TASK", "0")
        .env("DEVICE_ARGS", format!("--device {}", setting("--device")))
        .env(
            "PLAN_ARGS",
            format!("--size {} --seed {}", setting("--size"), setting("--seed")),
        )
        .envs(vars.iter().copied())
        .arg(work)
        .arg(out)
        .arg(photos)
        .output()
        .unwrap()
}

/// The variables `submit.sh`'s header lists (`#   NAME[, NAME]  what it is`).
fn script_variables(script: &Path) -> Vec<String> {
    let text = fs::read_to_string(script).unwrap();
    let header = text.split("# Variables").nth(1).unwrap();
    let names: Vec<String> = header
        .lines()
        .skip(1)
        .take_while(|l| l.starts_with("#   "))
        .flat_map(|l| {
            l[4..]
                .split_whitespace()
                .map(|w| w.trim_end_matches(','))
                .take_while(|w| {
                    !w.is_empty() && w.bytes().all(|b| b.is_ascii_uppercase() || b == b'_')
                })
                .map(str::to_string)
                .collect::<Vec<_>>()
        })
        .collect();
    assert!(
        names.len() > 10 && names.iter().any(|n| n == "DAVGGT"),
        "{names:?}"
    );
    names
}

/// Waits until the cluster's queue is empty; false after the time limit.
fn wait_for_queue(c: &Cluster) -> bool {
    let t0 = Instant::now();
    let done = wait_until("the pipeline", Duration::from_secs(240), || {
        c.queued().is_empty()
    });
    eprintln!("the pipeline took {:.1} s", t0.elapsed().as_secs_f64());
    done
}

/// Every job's log, for a failure's message.
fn all_job_logs(work: &Path) -> String {
    let mut jobs = String::new();
    if let Ok(rd) = fs::read_dir(work.join("slurm/logs")) {
        for e in rd {
            let p = e.unwrap().path();
            let text = fs::read_to_string(&p).unwrap_or_default();
            jobs += &format!("--- {}\n{text}\n", p.display());
        }
    }
    jobs
}

/// [`submit`] of the sample photos, then waits for the results; panics with every log when
/// they did not come.
fn submit_and_wait(c: &Cluster, model: &[String], work: &Path, out: &Path, vars: &[(&str, &str)]) {
    eprintln!("{}", ok(&submit(c, model, (work, out, &samples()), vars)));
    let done = wait_for_queue(c);
    if !(done && out.join("summary.json").is_file()) {
        panic!(
            "no results in {} (queue empty: {done})\n{}\n{}",
            out.display(),
            all_job_logs(work),
            c.logs()
        );
    }
}

/// `WORK/slurm/jobs.txt`: the kind of each job listed, in order (each with its numeric id), and
/// the text.
fn jobs_listed(work: &Path) -> (Vec<String>, String) {
    let text = fs::read_to_string(work.join("slurm/jobs.txt")).unwrap();
    let kinds = text
        .lines()
        .map(|l| {
            let mut words = l.split(' ');
            let kind = words.next().unwrap().to_string();
            let id = words.next().unwrap_or_default();
            assert!(id.parse::<u64>().is_ok(), "{kind}'s job id {id:?}:\n{text}");
            kind
        })
        .collect();
    (kinds, text)
}

/// Every job log of one kind (`plan`, `chunks`, `merge`), concatenated.
fn job_logs(work: &Path, kind: &str) -> String {
    let mut names: Vec<_> = fs::read_dir(work.join("slurm/logs"))
        .unwrap()
        .map(|e| e.unwrap().path())
        .filter(|p| {
            p.file_name()
                .unwrap()
                .to_string_lossy()
                .starts_with(&format!("{kind}-"))
        })
        .collect();
    names.sort();
    names
        .iter()
        .map(|p| fs::read_to_string(p).unwrap())
        .collect()
}

#[test]
fn slurm_pipeline_gives_reconstructs_bytes_and_reruns_only_a_failed_chunk() {
    let Some(m) = model() else {
        return;
    };
    let Some(tools) = tools() else {
        return;
    };
    let t0 = Instant::now();
    let cluster = Cluster::start(tools);
    eprintln!("the cluster came up in {:.1} s", t0.elapsed().as_secs_f64());
    let t = cluster.path("run");
    fs::create_dir(&t).unwrap();

    // 8 photos in 4 chunks, 2 chunks per array task: chunks 1-2 and 3.
    let direct = t.join("direct");
    let chunk_size = setting("--chunk-size");
    assert_eq!(reconstruct(&m, &direct, chunk_size), 4);
    let (work, out) = (t.join("work"), t.join("out"));
    let four = [
        ("CHUNK_SIZE", chunk_size),
        ("CHUNKS_PER_TASK", "2"),
        ("PARTITION", OTHER_PARTITION),
        ("EXTRA_SBATCH_ARGS", "--comment=davggt-test --nice=1"),
    ];
    submit_and_wait(&cluster, &m, &work, &out, &four);
    assert_same_results(&direct, &out);
    let (kinds, jobs) = jobs_listed(&work);
    assert_eq!(kinds, ["plan", "fanout", "chunks", "merge"], "{jobs}");
    assert!(
        jobs.contains(" array=0-1 chunks=1-3 per_task=2\n"),
        "{jobs}"
    );
    // Every job, each array task too, got the partition and the extra options.
    for line in jobs.lines() {
        let info = cluster.job_info(line.split(' ').nth(1).unwrap());
        let tasks = if line.starts_with("chunks ") { 2 } else { 1 };
        assert_eq!(info.lines().count(), tasks, "{info}");
        for task in info.lines() {
            let partition = format!(" Partition={OTHER_PARTITION} ");
            assert!(task.contains(&partition), "{task}");
            assert!(
                task.contains(" Comment=davggt-test") && task.contains(" Nice=1 "),
                "{task}"
            );
            assert!(task.contains(" JobState=COMPLETED "), "{task}");
        }
    }
    let ran = job_logs(&work, "chunks");
    for k in 1..4 {
        let n = ran.matches(&format!("chunk {k}: ")).count();
        assert_eq!(n, 1, "chunk {k} ran {n} times:\n{ran}");
    }
    assert!(!ran.contains("already done"), "{ran}");

    // A chunk job that fails (chunk 3's tokens damaged, as by a lost write): the merge leaves
    // the queue and nothing is written; chunk 2 (run again, its result removed) is kept. One
    // chunk to a task, one task at a time.
    let (tokens3, failed) = (work.join("tokens/3.safetensors"), t.join("failed"));
    let good_tokens = fs::read(&tokens3).unwrap();
    fs::write(&tokens3, b"damaged").unwrap();
    for k in [2, 3] {
        fs::remove_file(work.join(format!("chunks/{k}.safetensors"))).unwrap();
    }
    fs::remove_dir_all(work.join("slurm/logs")).unwrap();
    let throttled = [
        ("CHUNK_SIZE", chunk_size),
        ("CHUNKS_PER_TASK", "1"),
        ("MAX_PARALLEL", "1"),
    ];
    ok(&submit(
        &cluster,
        &m,
        (&work, &failed, &samples()),
        &throttled,
    ));
    assert!(
        wait_for_queue(&cluster),
        "jobs left waiting on a failed chunk"
    );
    let (_, jobs) = jobs_listed(&work);
    assert!(
        jobs.contains(" array=0-2%1 chunks=1-3 per_task=1\n"),
        "{jobs}"
    );
    let ran = job_logs(&work, "chunks");
    assert!(
        ran.contains("tokens/3.safetensors is not the plan's"),
        "{ran}"
    );
    assert!(work.join("chunks/2.safetensors").is_file(), "{ran}");
    assert!(!failed.exists() && job_logs(&work, "merge").is_empty());

    // Submitted again once the damage is repaired: only chunk 3 runs, and the merge writes
    // the same results.
    fs::write(&tokens3, good_tokens).unwrap();
    fs::remove_dir_all(work.join("slurm/logs")).unwrap();
    let again = t.join("again");
    submit_and_wait(&cluster, &m, &work, &again, &throttled);
    let planned = job_logs(&work, "plan");
    assert!(planned.contains("already holds this plan"), "{planned}");
    let ran = job_logs(&work, "chunks");
    assert_eq!(ran.matches("already done").count(), 2, "{ran}");
    let chunk3 = ran.matches("chunk 3: ").count();
    assert!(chunk3 == 1 && !ran.contains("chunk 3: already"), "{ran}");
    assert_same_results(&direct, &again);

    // One chunk (the plan runs it): no array, the merge straight after the plan.
    let (direct1, work1, out1) = (t.join("direct1"), t.join("work1"), t.join("out1"));
    assert_eq!(reconstruct(&m, &direct1, "8"), 1);
    submit_and_wait(&cluster, &m, &work1, &out1, &[("CHUNK_SIZE", "8")]);
    let (kinds, jobs) = jobs_listed(&work1);
    assert_eq!(kinds, ["plan", "fanout", "merge"], "{jobs}");
    assert_same_results(&direct1, &out1);

    // A photo that does not exist: refused by name before anything is submitted.
    let (work2, out2) = (t.join("work2"), t.join("out2"));
    let missing = t.join("no-such-photo.png");
    let o = submit(&cluster, &m, (&work2, &out2, &missing), &[]);
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(
        !o.status.success() && err.contains("no-such-photo.png"),
        "{err}"
    );
    assert!(cluster.queued().is_empty() && !work2.exists());

    // A plan that fails (a folder without photos): the jobs after it leave the queue rather
    // than wait for it forever, and nothing is written.
    let empty = t.join("empty");
    fs::create_dir(&empty).unwrap();
    ok(&submit(&cluster, &m, (&work2, &out2, &empty), &[]));
    assert!(
        wait_for_queue(&cluster),
        "jobs left waiting on a failed plan"
    );
    assert!(!out2.exists() && !work2.join("plan.json").exists());
    let planned = job_logs(&work2, "plan");
    assert!(planned.contains("error"), "{}", all_job_logs(&work2));
    assert_eq!(job_logs(&work2, "fanout"), "", "the fan-out job ran");
}

/// Every variable the scripts read is in `submit.sh`'s header, and every one listed there is
/// read (those the scripts set for each other, `DAVGGT_*`, and Slurm's own, `SLURM_*`, aside).
#[test]
fn submit_sh_documents_every_variable_it_reads() {
    let dir = Path::new(env!("CARGO_MANIFEST_DIR")).join("deploy/slurm");
    let listed = script_variables(&dir.join("submit.sh"));
    let mut read = std::collections::BTreeSet::new();
    for e in fs::read_dir(&dir).unwrap() {
        let text = fs::read_to_string(e.unwrap().path()).unwrap();
        for part in text.split("${").skip(1) {
            let name: String = part
                .chars()
                .take_while(|c| c.is_ascii_uppercase() || *c == '_')
                .collect();
            if !name.is_empty() && !name.starts_with("SLURM_") && !name.starts_with("DAVGGT_") {
                read.insert(name);
            }
        }
    }
    let listed: std::collections::BTreeSet<_> = listed.into_iter().collect();
    assert_eq!(read, listed, "read by the scripts vs listed in submit.sh");
}

/// `chunk_count` of `lib.sh` (how the fan-out job learns K) on a plan written pretty, as davggt
/// writes it, and compact, and its errors on a plan without chunks and on no plan at all.
#[test]
fn chunk_count_reads_the_plans_chunks() {
    let lib = Path::new(env!("CARGO_MANIFEST_DIR")).join("deploy/slurm/lib.sh");
    let tmp = tempfile::tempdir().unwrap();
    let count = |plan: &Path| {
        std::process::Command::new("bash")
            .arg("-c")
            .arg(r#". "$0" && chunk_count "$1""#)
            .arg(&lib)
            .arg(plan)
            .output()
            .unwrap()
    };
    let hashes: Vec<String> = (0..5).map(|k| format!("{k:064x}")).collect();
    let plan = serde_json::json!({
        "format": "davggt-work/1",
        "layout": {"chunks": [[0, 1], [0, 2]], "initial": [[0, 1, 2]]},
        "token_sha256": hashes,
        "similarity_sha256": null,
    });
    for (name, text) in [
        ("pretty.json", serde_json::to_string_pretty(&plan).unwrap()),
        ("compact.json", plan.to_string()),
    ] {
        let p = tmp.path().join(name);
        fs::write(&p, text).unwrap();
        let o = count(&p);
        assert_eq!(
            String::from_utf8_lossy(&o.stdout).trim(),
            "5",
            "{name}: {o:?}"
        );
    }
    let none = tmp.path().join("none.json");
    fs::write(&none, r#"{"format": "davggt-work/1"}"#).unwrap();
    let absent = tmp.path().join("absent.json");
    for (p, says) in [(&none, "names no chunk"), (&absent, "does not exist")] {
        let o = count(p);
        let err = String::from_utf8_lossy(&o.stderr);
        assert!(!o.status.success() && err.contains(says), "{err}");
        assert!(err.contains(&*p.display().to_string()), "{err}");
    }
}
