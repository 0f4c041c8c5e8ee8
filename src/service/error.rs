//! One error type for every route: a status code and a JSON body
//! `{"error": "...", "field": "..." | null, "allowed": ... | null}`.

use axum::Json;
use axum::http::StatusCode;
use axum::response::{IntoResponse, Response};
use serde_json::{Value, json};

/// An API error: what went wrong, which request field it concerns, and what is allowed.
#[derive(Clone, Debug, PartialEq)]
pub struct ApiError {
    /// HTTP status.
    pub status: StatusCode,
    /// A sentence a person can act on.
    pub error: String,
    /// The offending field, as a dotted path (`scenario.soil.packing.count`), when there is one.
    pub field: Option<String>,
    /// What is allowed instead: a range as text, or a list of accepted values (boxed: the
    /// error travels in every `Result` of the handlers).
    pub allowed: Option<Box<Value>>,
}

impl ApiError {
    /// An error with a status and a message, no field.
    pub fn new(status: StatusCode, error: impl Into<String>) -> Self {
        ApiError {
            status,
            error: error.into(),
            field: None,
            allowed: None,
        }
    }

    /// Name the field the error is about.
    pub fn field(mut self, field: impl Into<String>) -> Self {
        self.field = Some(field.into());
        self
    }

    /// Say what is allowed.
    pub fn allowed(mut self, allowed: impl Into<Value>) -> Self {
        self.allowed = Some(Box::new(allowed.into()));
        self
    }

    /// 400: the request cannot be read (bad JSON, a malformed id).
    pub fn bad_request(error: impl Into<String>) -> Self {
        Self::new(StatusCode::BAD_REQUEST, error)
    }

    /// 422: well-formed JSON whose content is not acceptable.
    pub fn invalid(field: impl Into<String>, error: impl Into<String>) -> Self {
        Self::new(StatusCode::UNPROCESSABLE_ENTITY, error).field(field)
    }

    /// 404.
    pub fn not_found(error: impl Into<String>) -> Self {
        Self::new(StatusCode::NOT_FOUND, error)
    }

    /// 500: a fault on the server's side (the store could not be written, ...).
    pub fn internal(error: impl Into<String>) -> Self {
        Self::new(StatusCode::INTERNAL_SERVER_ERROR, error)
    }

    /// The JSON body.
    pub fn body(&self) -> Value {
        json!({
            "error": self.error,
            "field": self.field,
            "allowed": self.allowed,
        })
    }
}

impl std::fmt::Display for ApiError {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(f, "{}: {}", self.status.as_u16(), self.error)?;
        if let Some(field) = &self.field {
            write!(f, " (field `{field}`)")?;
        }
        Ok(())
    }
}

impl std::error::Error for ApiError {}

impl IntoResponse for ApiError {
    fn into_response(self) -> Response {
        (self.status, Json(self.body())).into_response()
    }
}

/// Result of a handler.
pub type ApiResult<T> = Result<T, ApiError>;
