"""What a person looks at while a run goes and after it: Foxglove's well-known messages of the arm,
the part and the force (:mod:`.scene`), the live WebSocket server (:mod:`.live`) and the Foxglove
layout shipped with the package (:mod:`.layout`)."""
