//! rosbag2 directories (`ros2 bag record` output): `metadata.yaml` naming the storage and its
//! files, then `.mcap` files (read by [`super::McapFile`]) or `.db3` SQLite files (tables `topics`
//! and `messages`, CDR payloads: the same bytes an MCAP channel holds).

use super::{RecordingError, Result};
use serde::Deserialize;
use std::ops::ControlFlow;
use std::path::{Path, PathBuf};

/// How the bag stores its messages.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum BagStorage {
    Mcap,
    Sqlite3,
}

/// One topic as metadata.yaml lists it.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct BagTopic {
    pub name: String,
    pub type_name: String,
    pub messages: u64,
}

/// A rosbag2 directory whose metadata was read and whose files all exist.
#[derive(Debug, Clone)]
pub struct Bag {
    pub dir: PathBuf,
    pub storage: BagStorage,
    /// The storage files, in recorded order.
    pub files: Vec<PathBuf>,
    pub topics: Vec<BagTopic>,
}

#[derive(Deserialize)]
struct MetadataFile {
    rosbag2_bagfile_information: Metadata,
}

#[derive(Deserialize)]
struct Metadata {
    storage_identifier: String,
    relative_file_paths: Vec<String>,
    #[serde(default)]
    topics_with_message_count: Vec<TopicCount>,
    #[serde(default)]
    compression_format: String,
}

#[derive(Deserialize)]
struct TopicCount {
    topic_metadata: TopicMetadata,
    #[serde(default)]
    message_count: u64,
}

#[derive(Deserialize)]
struct TopicMetadata {
    name: String,
    #[serde(rename = "type")]
    type_name: String,
    #[serde(default)]
    serialization_format: String,
}

impl Bag {
    /// Whether `path` is a directory with a metadata.yaml (a bag, not a recording file).
    pub fn is_bag(path: &Path) -> bool {
        path.join("metadata.yaml").is_file()
    }

    pub fn open(dir: &Path) -> Result<Self> {
        let bad = |reason: String| RecordingError::Bag { path: dir.into(), reason };
        let meta_path = dir.join("metadata.yaml");
        let text = crate::text::read(&meta_path, crate::text::Syntax::Yaml).map_err(|e| RecordingError::Text(Box::new(e)))?;
        let meta = serde_yaml_ng::from_str::<MetadataFile>(&text).map_err(|e| bad(format!("metadata.yaml: {e}")))?.rosbag2_bagfile_information;
        let storage = match meta.storage_identifier.as_str() {
            "mcap" => BagStorage::Mcap,
            "sqlite3" => BagStorage::Sqlite3,
            other => return Err(bad(format!("storage {other:?} is not mcap or sqlite3"))),
        };
        if !meta.compression_format.is_empty() {
            return Err(bad(format!("{} compression: decompress it first (`ros2 bag decompress`)", meta.compression_format)));
        }
        if let Some(t) = meta.topics_with_message_count.iter().find(|t| !t.topic_metadata.serialization_format.is_empty() && t.topic_metadata.serialization_format != "cdr") {
            tracing::warn!("{}: topic {} is {}, not cdr; its messages will not decode", dir.display(), t.topic_metadata.name, t.topic_metadata.serialization_format);
        }
        let mut files = Vec::new();
        for rel in &meta.relative_file_paths {
            let rel = Path::new(rel);
            // Bag files live in the bag: an absolute or `..` path would read outside it.
            if rel.is_absolute() || rel.components().any(|c| matches!(c, std::path::Component::ParentDir)) {
                return Err(bad(format!("file {} is outside the bag directory", rel.display())));
            }
            let path = dir.join(rel);
            if !path.is_file() {
                return Err(bad(format!("file {} named in metadata.yaml is missing", rel.display())));
            }
            files.push(path);
        }
        if files.is_empty() {
            return Err(bad("metadata.yaml names no files".into()));
        }
        let topics = meta.topics_with_message_count.into_iter().map(|t| BagTopic { name: t.topic_metadata.name, type_name: t.topic_metadata.type_name, messages: t.message_count }).collect();
        Ok(Self { dir: dir.into(), storage, files, topics })
    }
}

/// One message of a .db3 file.
pub struct Db3Message<'a> {
    pub topic: &'a str,
    pub type_name: &'a str,
    pub log_time: u64,
    pub data: &'a [u8],
}

/// Calls `f` with each message of a rosbag2 SQLite file in time order, until it breaks; returns
/// how many were read. Errors name the file and how far it got.
pub fn for_each_db3_message(path: &Path, mut f: impl FnMut(Db3Message<'_>) -> ControlFlow<()>) -> Result<u64> {
    let mut read = 0u64;
    let err = |read: u64, e: rusqlite::Error| RecordingError::Bag { path: path.into(), reason: format!("SQLite, after {read} messages: {e}") };
    let db = rusqlite::Connection::open_with_flags(path, rusqlite::OpenFlags::SQLITE_OPEN_READ_ONLY | rusqlite::OpenFlags::SQLITE_OPEN_NO_MUTEX).map_err(|e| err(0, e))?;
    let mut topics = std::collections::HashMap::new();
    {
        let mut st = db.prepare("SELECT id, name, type FROM topics").map_err(|e| err(0, e))?;
        let mut rows = st.query([]).map_err(|e| err(0, e))?;
        while let Some(row) = rows.next().map_err(|e| err(0, e))? {
            topics.insert(row.get::<_, i64>(0).map_err(|e| err(0, e))?, (row.get::<_, String>(1).map_err(|e| err(0, e))?, row.get::<_, String>(2).map_err(|e| err(0, e))?));
        }
    }
    let mut st = db.prepare("SELECT topic_id, timestamp, data FROM messages ORDER BY timestamp, id").map_err(|e| err(0, e))?;
    let mut rows = st.query([]).map_err(|e| err(0, e))?;
    while let Some(row) = rows.next().map_err(|e| err(read, e))? {
        let topic_id: i64 = row.get(0).map_err(|e| err(read, e))?;
        let log_time: i64 = row.get(1).map_err(|e| err(read, e))?;
        let data = match row.get_ref(2).map_err(|e| err(read, e))? {
            rusqlite::types::ValueRef::Blob(b) => b,
            other => return Err(RecordingError::Bag { path: path.into(), reason: format!("message {read}: data is {:?}, not a blob", other.data_type()) }),
        };
        let Some((topic, type_name)) = topics.get(&topic_id) else {
            return Err(RecordingError::Bag { path: path.into(), reason: format!("message {read} names topic id {topic_id}, which the topics table does not have") });
        };
        read += 1;
        if f(Db3Message { topic, type_name, log_time: log_time.max(0) as u64, data }).is_break() {
            break;
        }
    }
    Ok(read)
}
