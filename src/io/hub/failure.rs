//! hf-hub's errors as sentences saying what failed and what to do.

use anyhow::anyhow;
use hf_hub::api::sync::ApiError;

use super::HubAccess;
use super::reference::HubFile;

/// hf-hub's error as a sentence saying what failed and what to do.
pub(super) fn explain(
    e: ApiError,
    access: &HubAccess,
    file: &HubFile,
    size: Option<u64>,
    done: u64,
) -> anyhow::Error {
    let label = file.label();
    let endpoint = &access.endpoint;
    let folder = file.cache_folder(&access.cache_dir);
    let elsewhere = "or download it where the Hub is reachable and pass `--weights PATH`";
    match e {
        ApiError::RequestError(e) => match *e {
            ureq::Error::Status(code, response) => {
                let hub_code = response.header("x-error-code").unwrap_or("").to_string();
                let hub_message = response
                    .header("x-error-message")
                    .map(|m| format!(" ({m})"))
                    .unwrap_or_default();
                let page = format!("{endpoint}/{}", file.repo);
                match (code, hub_code.as_str()) {
                    (_, "RepoNotFound") => anyhow!(
                        "{endpoint} has no repository {} (or it is private and needs HF_TOKEN): \
                         answered {code}{hub_message} for {label}",
                        file.repo
                    ),
                    (_, "RevisionNotFound") => anyhow!(
                        "{} has no revision {} on {endpoint}{hub_message}",
                        file.repo,
                        file.revision
                    ),
                    (_, "EntryNotFound") | (404, _) => anyhow!(
                        "{endpoint} has no file {} in {} at revision {} (answered \
                         {code}{hub_message}): check the name on {page}",
                        file.file,
                        file.repo,
                        file.revision
                    ),
                    (401 | 403, _) => {
                        let token = if access.token.is_some() {
                            "the token given (HF_TOKEN or the token file) was refused or its \
                             account has no access"
                        } else {
                            "no token was given"
                        };
                        anyhow!(
                            "{endpoint} refused {label} ({code}{hub_message}): the repository is \
                             gated or private and {token}. Accept the licence on the model page \
                             {page} and set HF_TOKEN to an access token of that account \
                             (https://huggingface.co/settings/tokens)"
                        )
                    }
                    _ => anyhow!(
                        "{endpoint} answered {code} {}{hub_message} for {}; try again later, \
                         {elsewhere}",
                        response.status_text(),
                        file.url(endpoint)
                    ),
                }
            }
            ureq::Error::Transport(t) => {
                let mut cause = t.kind().to_string();
                if let Some(m) = t.message() {
                    cause += &format!(": {m}");
                }
                if let Some(s) = std::error::Error::source(&t) {
                    cause += &format!(": {s}");
                }
                anyhow!(
                    "could not reach {endpoint} to download {label}: {cause}. Check the network \
                     connection (and HF_ENDPOINT, or a proxy in HTTPS_PROXY), {elsewhere}, or set \
                     HF_HUB_OFFLINE=1 to use only the Hugging Face cache"
                )
            }
        },
        ApiError::IoError(e) => match size {
            Some(size) => anyhow!(
                "downloading {label} from {endpoint} stopped after {done} of {size} bytes: {e}. \
                 Run the command again to resume (the partial file stays in {})",
                folder.join("blobs").display()
            ),
            None => anyhow!(
                "could not write the Hugging Face cache {} for {label}: {e} (set HF_HOME to a \
                 writable folder)",
                access.cache_dir.display()
            ),
        },
        ApiError::MissingHeader(h) | ApiError::InvalidHeader(h) => anyhow!(
            "{endpoint} does not answer like the Hugging Face Hub: its answer for {} has no valid \
             {h} header (check HF_ENDPOINT)",
            file.url(endpoint)
        ),
        ApiError::ParseIntError(_) => anyhow!(
            "{endpoint} does not answer like the Hugging Face Hub: its Content-Range for {} is not \
             a byte count (check HF_ENDPOINT)",
            file.url(endpoint)
        ),
        ApiError::InvalidResume => anyhow!(
            "the partial download of {label} in {} is larger than the file on {endpoint}: delete \
             the `.part` files there and run again",
            folder.join("blobs").display()
        ),
        ApiError::LockAcquisition(lock) => anyhow!(
            "another process is downloading {label} (it holds {}): wait for it to finish and run \
             again",
            lock.display()
        ),
        other => anyhow!("downloading {label} from {endpoint}: {other}"),
    }
}
