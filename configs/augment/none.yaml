rotation: null
elastic: null
