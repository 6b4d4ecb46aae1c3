csv:
  _target_: zoo.loggers.CSVLogger   # Lightning's, continuing a resumed run's metrics.csv
  save_dir: ${run_dir}
  name: logs
  version: ""
  resume_ckpt: ${oc.select:ckpt_path,null}   # fit ckpt_path=...: keep metrics.csv's rows up to that checkpoint
