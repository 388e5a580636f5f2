//! The one-line error message the program prints: the error and its causes, each cause
//! only once (a library error whose own message already ends with its source's text would
//! otherwise print that text twice, `photos/x: No such file … (os error 2): No such file …`).

/// `error` and its chain of causes joined by `: `, leaving out a cause whose text the
/// message already holds.
pub fn error_message(error: &anyhow::Error) -> String {
    let mut message = error.to_string();
    for cause in error.chain().skip(1) {
        let text = cause.to_string();
        if !message.contains(&text) {
            message.push_str(": ");
            message.push_str(&text);
        }
    }
    message
}

#[cfg(test)]
mod tests {
    use super::*;

    #[derive(Debug, thiserror::Error)]
    #[error("{path}: {source}")]
    struct Wrapped {
        path: String,
        source: std::io::Error,
    }

    #[test]
    fn a_source_already_in_the_message_is_not_repeated() {
        let io = std::io::Error::new(std::io::ErrorKind::NotFound, "No such file or directory (os error 2)");
        let err = anyhow::Error::new(Wrapped { path: "photos/missing".into(), source: io });
        assert_eq!(error_message(&err), "photos/missing: No such file or directory (os error 2)");
    }

    #[test]
    fn context_and_new_causes_are_kept() {
        let err = anyhow::anyhow!("disk full").context("writing run/report.json");
        assert_eq!(error_message(&err), "writing run/report.json: disk full");
    }
}
