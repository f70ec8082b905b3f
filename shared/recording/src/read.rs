//! Reading a recording back: its metadata, attachments and messages (what `aerograsp replay`
//! and playback need; any other tool may use the Python `mcap` reader or Foxglove).

use std::collections::BTreeMap;
use std::fs::File;
use std::path::{Path, PathBuf};

use anyhow::{bail, Context, Result};

/// One message as recorded: its channel's topic (without the leading `/`), its MCAP log time
/// and its JSON.
#[derive(Debug, Clone)]
pub struct RecordedMessage {
    pub topic: String,
    pub log_time: u64,
    pub data: Vec<u8>,
}

/// A recording on disk and its summary section. Messages are streamed from the file, a chunk
/// at a time, never the whole file in memory (an hour of flight is gigabytes).
pub struct RecordingFile {
    pub path: PathBuf,
    summary: mcap::Summary,
}

impl RecordingFile {
    /// Open `path` and read its summary. A file without one (a recorder killed before it
    /// closed the file) is refused: its metadata and attachments, which say what flew, are
    /// found through that section's indexes.
    pub fn open(path: &Path) -> Result<Self> {
        use mcap::sans_io::summary_reader::{
            SummaryReadEvent, SummaryReader, SummaryReaderOptions,
        };
        use std::io::{Read, Seek};
        let mut file = File::open(path).with_context(|| format!("reading {}", path.display()))?;
        let size = file.metadata()?.len();
        let mut reader =
            SummaryReader::new_with_options(SummaryReaderOptions::default().with_file_size(size));
        while let Some(event) = reader.next_event() {
            match event.with_context(|| format!("{}: not a readable MCAP file", path.display()))? {
                SummaryReadEvent::ReadRequest(n) => {
                    let read = file.read(reader.insert(n))?;
                    reader.notify_read(read);
                }
                SummaryReadEvent::SeekRequest(to) => {
                    let pos = file.seek(to)?;
                    reader.notify_seeked(pos);
                }
            }
        }
        let Some(summary) = reader.finish() else {
            bail!(
                "{}: the file has no summary section (the recording was not closed: its recorder \
                 died or is still writing)",
                path.display()
            );
        };
        Ok(Self {
            path: path.to_path_buf(),
            summary,
        })
    }

    /// The bytes of one record the summary indexes (`offset`, `length` in the file).
    fn record_bytes(&self, offset: u64, length: u64) -> Result<Vec<u8>> {
        use std::io::{Read, Seek, SeekFrom};
        let mut file = File::open(&self.path)?;
        let size = file.metadata()?.len();
        if offset.checked_add(length).is_none_or(|end| end > size) {
            bail!(
                "{}: damaged: an index points past the end of the file",
                self.path.display()
            );
        }
        file.seek(SeekFrom::Start(offset))?;
        let mut buf = vec![0; usize::try_from(length)?];
        file.read_exact(&mut buf)
            .with_context(|| format!("{}: a record past the end", self.path.display()))?;
        Ok(buf)
    }

    /// The metadata record `name`, if the file has one.
    pub fn metadata(&self, name: &str) -> Result<Option<BTreeMap<String, String>>> {
        for index in &self.summary.metadata_indexes {
            if index.name == name {
                let bytes = self.record_bytes(index.offset, index.length)?;
                let local = mcap::records::MetadataIndex {
                    offset: 0,
                    ..index.clone()
                };
                let m = mcap::read::metadata(&bytes, &local)
                    .with_context(|| format!("{}: metadata {name:?}", self.path.display()))?;
                return Ok(Some(m.metadata));
            }
        }
        Ok(None)
    }

    /// The attachment its summary indexes at `index`: its name and content.
    fn read_attachment(&self, index: &mcap::records::AttachmentIndex) -> Result<(String, Vec<u8>)> {
        let bytes = self.record_bytes(index.offset, index.length)?;
        let local = mcap::records::AttachmentIndex {
            offset: 0,
            ..index.clone()
        };
        let a = mcap::read::attachment(&bytes, &local)
            .with_context(|| format!("{}: attachment {:?}", self.path.display(), index.name))?;
        Ok((a.name, a.data.into_owned()))
    }

    /// Every attachment: its name and content.
    pub fn attachments(&self) -> Result<Vec<(String, Vec<u8>)>> {
        self.summary
            .attachment_indexes
            .iter()
            .map(|index| self.read_attachment(index))
            .collect()
    }

    /// The attachment `name`, if the file has one (only that one is read).
    pub fn attachment(&self, name: &str) -> Result<Option<Vec<u8>>> {
        self.summary
            .attachment_indexes
            .iter()
            .find(|index| index.name == name)
            .map(|index| self.read_attachment(index).map(|(_, d)| d))
            .transpose()
    }

    /// Every message in file order, streamed.
    pub fn messages(&self) -> Result<Messages> {
        let file =
            File::open(&self.path).with_context(|| format!("reading {}", self.path.display()))?;
        Ok(Messages {
            path: self.path.clone(),
            file,
            reader: mcap::sans_io::linear_reader::LinearReader::new(),
            topics: BTreeMap::new(),
        })
    }
}

/// The messages of a recording, read from its file a chunk at a time.
pub struct Messages {
    path: PathBuf,
    file: File,
    reader: mcap::sans_io::linear_reader::LinearReader,
    /// Channel id → topic, from the channel records seen so far.
    topics: BTreeMap<u16, String>,
}

impl Iterator for Messages {
    type Item = Result<RecordedMessage>;

    fn next(&mut self) -> Option<Self::Item> {
        use mcap::sans_io::linear_reader::LinearReadEvent;
        use std::io::Read;
        let damaged = |path: &Path, e: &dyn std::fmt::Display| {
            anyhow::anyhow!("{}: damaged: {e}", path.display())
        };
        loop {
            let event = match self.reader.next_event()? {
                Ok(e) => e,
                Err(e) => return Some(Err(damaged(&self.path, &e))),
            };
            match event {
                LinearReadEvent::ReadRequest(need) => {
                    match self.file.read(self.reader.insert(need)) {
                        Ok(n) => self.reader.notify_read(n),
                        Err(e) => return Some(Err(damaged(&self.path, &e))),
                    }
                }
                LinearReadEvent::Record { opcode, data } => {
                    match mcap::parse_record(opcode, data) {
                        Ok(mcap::records::Record::Channel(c)) => {
                            self.topics
                                .insert(c.id, c.topic.trim_start_matches('/').to_string());
                        }
                        Ok(mcap::records::Record::Message { header, data }) => {
                            let Some(topic) = self.topics.get(&header.channel_id) else {
                                return Some(Err(damaged(
                                    &self.path,
                                    &format!("a message on unknown channel {}", header.channel_id),
                                )));
                            };
                            return Some(Ok(RecordedMessage {
                                topic: topic.clone(),
                                log_time: header.log_time,
                                data: data.into_owned(),
                            }));
                        }
                        Ok(_) => {}
                        Err(e) => return Some(Err(damaged(&self.path, &e))),
                    }
                }
            }
        }
    }
}

/// The folder of one publisher's tracks under `dir`: its process slot and generation.
pub fn track_dir(dir: &Path, slot: u32, generation: u32) -> PathBuf {
    dir.join(format!("p{slot}.g{generation}"))
}

/// Split `file`'s messages into tracks under `dir`, one JSON-lines file per publisher (process
/// slot and generation) and topic, `p{SLOT}.g{GEN}/{TOPIC}.jsonl`, in file order: what each
/// playback process reads (its own samples only, at once, instead of the whole recording).
/// Returns the number of tracks written.
pub fn write_tracks(file: &RecordingFile, dir: &Path) -> Result<usize> {
    use std::io::Write;
    #[derive(serde::Deserialize)]
    struct Publisher {
        producer: u32,
        generation: u32,
    }
    #[derive(serde::Deserialize)]
    struct Headed {
        header: Publisher,
    }
    let mut open: BTreeMap<(u32, u32, String), std::io::BufWriter<std::fs::File>> = BTreeMap::new();
    let mut seen = std::collections::BTreeSet::new();
    for m in file.messages()? {
        let m = m?;
        // Only the topics a playback publishes: a channel's name comes from the file, and
        // becomes a file name here.
        if !crate::RECORDED_TOPICS.contains(&m.topic.as_str()) {
            continue;
        }
        let Ok(h) = serde_json::from_slice::<Headed>(&m.data) else {
            bail!(
                "{}: a message on /{} has no sample header",
                file.path.display(),
                m.topic
            );
        };
        // Every publisher's folder, even one with nothing to play back but heartbeats: a
        // playback whose folder is missing is a generation the recorded flight never had.
        let d = track_dir(dir, h.header.producer, h.header.generation);
        if seen.insert((h.header.producer, h.header.generation)) {
            std::fs::create_dir_all(&d).with_context(|| format!("creating {}", d.display()))?;
        }
        if crate::compare::NOT_COMPARED.contains(&m.topic.as_str()) {
            continue;
        }
        let key = (h.header.producer, h.header.generation, m.topic.clone());
        if !open.contains_key(&key) {
            let p = d.join(format!("{}.jsonl", m.topic));
            let f =
                std::fs::File::create(&p).with_context(|| format!("creating {}", p.display()))?;
            open.insert(key.clone(), std::io::BufWriter::new(f));
        }
        let w = open.get_mut(&key).expect("inserted above");
        w.write_all(&m.data)?;
        w.write_all(b"\n")?;
    }
    let n = open.len();
    for (_, mut w) in open {
        w.flush()?;
    }
    Ok(n)
}
